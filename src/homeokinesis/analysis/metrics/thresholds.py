"""The thresholds of the metrics' definitions (docs/snake.md, docs/stamper.md and
docs/model-files.md define each metric from them); ``metrics.json`` records their values
under ``"thresholds"`` (:data:`THRESHOLDS`, and a robot entry's own, e.g.
:data:`MODEL_THRESHOLDS`). Durations are in control steps.
"""

from __future__ import annotations

from homeokinesis.analysis import behaviour as B

#: Motion onset: a window counts as active when the windowed mean of |x| (mean over the
#: joint channels of the joint speed / top speed) is strictly above this; the onset is
#: the first step after which every window stays active for ONSET_STRETCH_STEPS
#: (analysis.behaviour).
ONSET_THRESHOLD = 0.15
#: Motion onset: length of the sliding window, control steps (ceil(100 / log_every) rows).
ONSET_WINDOW_STEPS = 100
#: C/A statistics "after onset" average the params rows with step in [onset, onset + this).
AFTER_WINDOW_STEPS = 10_000
#: C/A statistics "end" average the last ceil(this * rows) params rows.
END_FRACTION = 0.1
#: Sit-up: posture = altitude_max - altitude_min strictly above this, m (lying flat gives
#: about 0, one segment standing upright about 0.4).
SIT_UP_THRESHOLD = 0.3
#: Sit-up: an episode counts when it lasts at least this many control steps.
MIN_SIT_UP_STEPS = 10
#: Jump: altitude_min (the lowest segment centre) strictly above this, m (paper Sec. 4).
JUMP_THRESHOLD = 0.5
#: Jump: an episode counts when it lasts at least this many control steps.
MIN_JUMP_STEPS = 2
#: Saturation: a motor value counts as saturated when |y_i| is strictly above this.
SATURATION_LEVEL = 0.99
#: Saturation "most of the time": the share of saturated (row, motor) pairs above which a
#: run's summary warns.
SATURATION_MOST = 0.5
#: Chatter above this share of (step, motor) pairs: the summary warns (the target is less).
CHATTER_MAX = 0.05
#: Flip: a step pair counts when strictly more than this share of the motors change sign.
FLIP_MAJORITY = 0.5
#: Entanglement: an episode of contact counts when it lasts at least this many steps (2 s at
#: a 10 ms control interval).
ENTANGLE_MIN_STEPS = 200
#: Entanglement: contact-free gaps shorter than this many steps do not end an episode.
ENTANGLE_MAX_GAP_STEPS = 10
#: Steps at which the area covered by the centre's track is reported (those <= the last step,
#: plus the last step itself).
AREA_GROWTH_STEPS = (10_000, 20_000, 50_000, 100_000, 165_000, 200_000)
#: Observables that mark an agent as a snake.
SNAKE_OBSERVABLES = ("altitude_max", "altitude_min")

#: Joint range visited (model files): each joint's range is split into this many equal
#: bins; the share visited is the share of bins holding at least one logged position.
RANGE_BINS = 20
#: Observables of a model file's root body (robots.model_file).
MODEL_OBSERVABLES = ("root_x", "root_y", "root_z", "root_up")

MODEL_THRESHOLDS = {"RANGE_BINS": RANGE_BINS}

THRESHOLDS = {
    "ONSET_THRESHOLD": ONSET_THRESHOLD,
    "ONSET_WINDOW_STEPS": ONSET_WINDOW_STEPS,
    "AFTER_WINDOW_STEPS": AFTER_WINDOW_STEPS,
    "END_FRACTION": END_FRACTION,
    "SIT_UP_THRESHOLD": SIT_UP_THRESHOLD,
    "MIN_SIT_UP_STEPS": MIN_SIT_UP_STEPS,
    "JUMP_THRESHOLD": JUMP_THRESHOLD,
    "MIN_JUMP_STEPS": MIN_JUMP_STEPS,
    "SATURATION_LEVEL": SATURATION_LEVEL,
    "FLIP_MAJORITY": FLIP_MAJORITY,
    "ENTANGLE_MIN_STEPS": ENTANGLE_MIN_STEPS,
    "ENTANGLE_MAX_GAP_STEPS": ENTANGLE_MAX_GAP_STEPS,
    "AREA_GROWTH_STEPS": list(AREA_GROWTH_STEPS),
    "SATURATION_MOST": SATURATION_MOST,
    "CHATTER_MAX": CHATTER_MAX,
    **B.BEHAVIOUR_THRESHOLDS,
}
