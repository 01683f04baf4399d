"""The optional rerun-sdk (the extra ``[live]``), imported on first use only: a run
without a live view never imports it."""

from __future__ import annotations

from typing import Any

from homeokinesis.errors import HomeokinesisError


def _rerun() -> Any:
    """The rerun module, or an error saying how to install it."""
    try:
        import rerun
    except ImportError as exc:
        raise HomeokinesisError(
            f"the live view needs the rerun-sdk package ({exc}); install the extra: "
            "pip install 'homeokinesis[live]'"
        ) from exc
    return rerun
