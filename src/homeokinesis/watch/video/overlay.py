"""What is drawn onto a video's frames with Pillow: the agents' sensor traces in a strip
below the picture (:class:`TraceOverlay`, :func:`strip_height`) and the step label
(:class:`StepLabel`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

_TAB10 = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


class TraceOverlay:
    """The agents' sensor traces in a strip below the picture.

    The traces are drawn with Pillow (a dependency of imageio and matplotlib) straight
    into the frame: about a millisecond per frame, where a matplotlib figure takes tens.

    Args:
        steps: (T,) the logged steps.
        traces: per agent, (T, n) its sensor values.
        names: per agent, its prefix (drawn at its band).
        step_seconds: simulated time of one control step, s.
        window_steps: steps shown in the strip, centred on the current step.
        width: frame width, pixels.
        strip: strip height, pixels.
        span: first and last step shown in the video (fixes the traces' scale).
    """

    def __init__(
        self,
        steps: np.ndarray,
        traces: Sequence[np.ndarray],
        names: Sequence[str],
        *,
        step_seconds: float,
        window_steps: int,
        width: int,
        strip: int,
        span: tuple[int, int],
    ) -> None:
        from PIL import Image, ImageDraw, ImageFont  # Pillow: a dependency of imageio

        self.steps, self.traces, self.names = steps, list(traces), list(names)
        self.step_seconds, self.window = step_seconds, window_steps
        self.width, self.strip = width, strip
        lo, hi = np.searchsorted(steps, [span[0] - window_steps, span[1] + window_steps])
        self.ranges = []
        for x in self.traces:
            shown = x[lo:hi]
            shown = shown[np.isfinite(shown)]
            a, b = (float(shown.min()), float(shown.max())) if shown.size else (-1.0, 1.0)
            self.ranges.append((a, b) if b - a > 1e-9 else (a - 1.0, b + 1.0))
        self._Image, self._ImageDraw = Image, ImageDraw
        self._strip = Image.new("RGB", (width, max(strip, 1)))
        self._draw = ImageDraw.Draw(self._strip)
        self._font = _font(ImageFont, max(9, strip // 9))

    def draw(self, frame: np.ndarray, step: int, picture_height: int) -> None:
        """Draw the strip of ``frame`` (picture_height + strip, width, 3) at control
        ``step``."""
        if self.strip <= 0:
            return
        d = self._draw
        w, h = self.width, self.strip
        d.rectangle((0, 0, w, h), fill=(18, 18, 22))
        half = self.window / 2
        i0, i1 = np.searchsorted(self.steps, [step - half, step + half + 1])
        bands = max(1, len(self.traces))
        band = h / bands
        for a, (x, (lo, hi), name) in enumerate(zip(self.traces, self.ranges, self.names)):
            top = a * band
            if a:
                d.line((0, top, w, top), fill=(70, 70, 80))
            if lo < 0 < hi:
                z = top + 2 + (hi / (hi - lo)) * (band - 4)
                d.line((0, z, w, z), fill=(50, 50, 58))
            n = i1 - i0
            if n >= 2:
                idx = np.unique(np.linspace(i0, i1 - 1, min(n, 2 * w)).astype(np.int64))
                px = (self.steps[idx] - (step - half)) * (w / self.window)
                for c in range(x.shape[1]):
                    py = top + 2 + (hi - x[idx, c]) / (hi - lo) * (band - 4)
                    ok = np.isfinite(py)
                    pts = np.column_stack((px[ok], py[ok])).ravel().tolist()
                    if len(pts) >= 4:
                        d.line(pts, fill=_TAB10[c % len(_TAB10)], width=1)
            d.text((3, top + 1), f"{name} x", fill=(200, 200, 210), font=self._font)
        d.line((w / 2, 0, w / 2, h), fill=(235, 235, 235))
        frame[picture_height:] = np.asarray(self._strip)


class StepLabel:
    """The step, the simulated time and a note, white with a dark outline, at the top
    left of a picture (Pillow's own font, ``width / 40`` pixels high).

    Args:
        width: picture width, pixels.
        step_seconds: simulated time of one control step, s.
    """

    def __init__(self, width: int, *, step_seconds: float) -> None:
        from PIL import Image, ImageDraw, ImageFont

        self._Image, self._ImageDraw = Image, ImageDraw
        self.step_seconds = step_seconds
        self._font = _font(ImageFont, max(10, int(width / 40)))

    def draw(self, picture: np.ndarray, step: int, note: str = "") -> None:
        """Write control ``step``, its time and ``note`` onto ``picture`` (h, w, 3)."""
        steps = f"{step:,}".replace(",", " ")
        text = f"step {steps}   t = {step * self.step_seconds:.2f} s"
        if note:
            text += f"   {note}"
        font = self._font
        _, _, x1, y1 = font.getbbox(text, stroke_width=2)
        w, h = min(picture.shape[1], x1 + 8), min(picture.shape[0], y1 + 6)
        patch = self._Image.fromarray(picture[:h, :w])
        self._ImageDraw.Draw(patch).text(
            (4, 3), text, fill=(255, 255, 255), font=font, stroke_width=2, stroke_fill=(0, 0, 0)
        )
        picture[:h, :w] = np.asarray(patch)


def _font(image_font: Any, size: int) -> Any:
    """Pillow's own font at ``size`` pixels (a bitmap font on Pillow < 10.1)."""
    try:
        return image_font.load_default(size=size)
    except TypeError:
        return image_font.load_default()


def strip_height(height: int) -> int:
    """Rows of the sensor strip that ``overlay=True`` adds below a picture ``height`` high
    (a multiple of 8, as video codecs want)."""
    return max(32, 8 * round(height * 0.3 / 8))
