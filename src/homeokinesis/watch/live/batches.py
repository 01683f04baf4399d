"""Arrow record batches of many entities' columns, sent to Rerun in one call."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


class Columns:
    """Arrow record batches of many entities' components on the ``step`` timeline.

    One ``send_record_batch`` call sends every entity's column of a block (Rerun splits
    it into one chunk per entity); one ``send_columns`` call per entity costs about
    0.25 ms each, which is more than the loop can spare per block.

    Args:
        rr: the rerun module.
    """

    def __init__(self, rr: Any) -> None:
        import pyarrow as pa

        self.rr, self.pa = rr, pa
        self.index = pa.field(
            "step", pa.int64(), metadata={b"rerun:kind": b"index", b"rerun:index_name": b"step"}
        )
        self.types = {
            "scalar": pa.float64(),
            "scalars": pa.list_(pa.float64()),
            "translation": rr.components.Translation3DBatch([[0, 0, 0]]).as_arrow_array().type,
            "quaternion": rr.components.RotationQuatBatch([[0, 0, 0, 1]]).as_arrow_array().type,
            "tensor": rr.components.TensorDataBatch._ARROW_DATATYPE,
        }
        self.descriptors = {
            "scalar": rr.Scalars.descriptor_scalars(),
            "scalars": rr.Scalars.descriptor_scalars(),
            "translation": rr.Transform3D.descriptor_translation(),
            "quaternion": rr.Transform3D.descriptor_quaternion(),
            "tensor": rr.Tensor.descriptor_data(),
        }
        self._empty_buffers = [
            pa.array([], f.type) for f in self.types["tensor"].field("buffer").type
        ]

    def schema(self, columns: Sequence[tuple[str, str]]) -> Any:
        """The schema of a batch of (entity path, kind) columns, kind one of
        scalar, scalars (several instances a row), translation, quaternion, tensor."""
        fields = [self.index]
        for path, kind in columns:
            d = self.descriptors[kind]
            meta = {
                b"rerun:kind": b"data",
                b"rerun:entity_path": f"/{path}".encode(),
                b"rerun:archetype": d.archetype.encode(),
                b"rerun:component": d.component.encode(),
                b"rerun:component_type": d.component_type.encode(),
            }
            fields.append(self.pa.field(f"/{path}:{d.component}", self.types[kind], metadata=meta))
        return self.pa.schema(fields)

    def send(self, rec: Any, schema: Any, steps: np.ndarray, arrays: Sequence[Any]) -> None:
        """Send one batch: ``steps`` (n,) and an Arrow array (n,) per schema column."""
        pa = self.pa
        batch = pa.RecordBatch.from_arrays([pa.array(steps, pa.int64()), *arrays], schema=schema)
        self.rr.send_record_batch(batch, recording=rec)

    def vectors(self, values: np.ndarray) -> Any:
        """Rows of instances (n, k) as a list array: k scalars a row."""
        pa = self.pa
        n, k = values.shape
        offsets = pa.array(np.arange(0, n * k + 1, k, dtype=np.int32))
        flat = pa.array(np.ascontiguousarray(values, dtype=np.float64).reshape(-1))
        return pa.ListArray.from_arrays(offsets, flat, type=self.types["scalars"])

    def fixed(self, values: np.ndarray, kind: str) -> Any:
        """Rows of 3- or 4-vectors (..., k) as Rerun's fixed-size lists of float32."""
        pa = self.pa
        flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
        return pa.FixedSizeListArray.from_arrays(flat, type=self.types[kind])

    def tensors(self, mats: np.ndarray, dims: tuple[str, str]) -> Any:
        """2-D tensors (n, rows, cols) as one ``TensorData`` array.

        Rerun's ``Tensor.columns`` takes one tensor only, and converting one at a time
        costs about 0.3 ms a matrix; this builds all n at once (its layout is checked
        against Rerun's own conversion in the tests).
        """
        pa = self.pa
        n, r, c = mats.shape
        t = self.types["tensor"]
        two = pa.array(np.arange(0, 2 * n + 1, 2, dtype=np.int32))
        shape = pa.ListArray.from_arrays(
            two,
            pa.array(np.tile(np.array([r, c], dtype=np.uint64), n)),
            type=t.field("shape").type,
        )
        names = pa.ListArray.from_arrays(
            two, pa.array(list(dims) * n, pa.string()), type=t.field("names").type
        )
        union = t.field("buffer").type
        offsets = pa.array(np.arange(0, n * r * c + 1, r * c, dtype=np.int32))
        values = pa.array(np.ascontiguousarray(mats, dtype=np.float64).reshape(-1))
        f64 = [f.name for f in union].index("F64")
        children = list(self._empty_buffers)
        children[f64] = pa.ListArray.from_arrays(offsets, values, type=union[f64].type)
        code = union.type_codes[f64]
        buffer = pa.UnionArray.from_buffers(
            union,
            n,
            [
                None,
                pa.py_buffer(np.full(n, code, dtype=np.int8)),
                pa.py_buffer(np.arange(n, dtype=np.int32)),
            ],
            children=children,
        )
        return pa.StructArray.from_arrays([shape, names, buffer], fields=list(t))
