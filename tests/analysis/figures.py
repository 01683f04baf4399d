"""A check that a figure shows something: not blank, not one colour's solid band.

The figures of issue 22 drew 200 000 points a channel as a band of the last channel's
colour, over 15-20% of the image (and about half of its coloured pixels); a figure of
lines covers a few percent with many colours.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image

#: Least share of the image's pixels in colour (not white, grey or black): blank axes,
#: text and ticks have none.
MIN_COLOURED = 0.001
#: Most share of the image's pixels that one colour may cover (colours quantised to 8
#: levels a channel): more is a solid band (the stamper's figure 2, two noisy sensors
#: drawn in full, covers 6%).
MAX_ONE_COLOUR = 0.10


def content_problem(path: Path | bytes, name: str = "") -> str | None:
    """Why the PNG at ``path`` (or PNG bytes called ``name``) shows no readable content,
    or None if it does."""
    if isinstance(path, bytes):
        image = Image.open(io.BytesIO(path))
        path = Path(name or "image")
    else:
        image = Image.open(path)
    rgb = np.asarray(image.convert("RGB")).astype(np.int16)
    coloured = rgb.max(axis=-1) - rgb.min(axis=-1) > 60
    share = coloured.mean()
    if share < MIN_COLOURED:
        return f"{path.name}: only {share:.2%} of its pixels are coloured (blank?)"
    q = rgb[coloured] // 32
    _, counts = np.unique(q[:, 0] * 64 + q[:, 1] * 8 + q[:, 2], return_counts=True)
    top = counts.max() / coloured.size
    if top > MAX_ONE_COLOUR:
        return f"{path.name}: one colour covers {top:.1%} of it (a solid band?)"
    return None
