"""Behaviour metrics of a run, computed from its logs on disk (paper Sec. 4, Figs. 6-8).

Every threshold is a module-level constant of :mod:`.thresholds`; docs/snake.md,
docs/stamper.md and docs/model-files.md define each metric from them, and
``metrics.json`` records their values under ``"thresholds"``. Durations are in control
steps: a logged row stands for ``log_every`` steps, so an episode of rows ``a..b`` lasts
``step[b] - step[a] + log_every`` steps.

Generic metrics are computed for every agent; the snake metrics (motion onset, the C/A
statistics around it, altitudes, the centre's track) only for agents whose signals have
the snake observables ``altitude_max`` and ``altitude_min``, each only where its columns
exist. A robot's own metrics come from its registry entry (``metrics``, e.g. the
stamper's, or :func:`model_metrics` for a model file); robots no longer registered get
the generic metrics.

MuJoCo resets (the signals column ``mujoco_resets``, :mod:`homeokinesis.analysis.behaviour`)
are counted, and every behaviour metric leaves out the rows at which one happened and
every difference of two rows that spans one.

The parts: :mod:`.thresholds` (the constants), :mod:`.arrays` (the building blocks on
arrays), :mod:`.agent` (the generic metrics of one agent), :mod:`.model_file` (the
metrics of a model file's body) and :mod:`.run` (a run directory's metrics and
``metrics.json``). Every public name is importable from here; robot entries name
functions here as ``"homeokinesis.analysis.metrics:function"``.
"""

from homeokinesis.analysis.metrics.agent import agent_shape
from homeokinesis.analysis.metrics.arrays import (
    HULL_DIRECTIONS,
    activity,
    convex_hull,
    diag_mean,
    episodes,
    flip_fraction,
    hull_area,
    hull_area_growth,
    joint_speed,
    last_quiet_step,
    motion_onset_step,
    offdiag_mean_abs,
    onset_windows,
    path_length,
    phase_means,
    polygon_area,
    position_speed,
    saturation_fraction,
    self_coupling_dominant_fraction,
)
from homeokinesis.analysis.metrics.model_file import (
    DEAD_MOTION,
    OFF_FLOOR_MARGIN,
    end_motion,
    model_joint_speed,
    model_metric_columns,
    model_metrics,
    model_run_metrics,
    range_visited,
)
from homeokinesis.analysis.metrics.run import (
    compute_metrics,
    snake_speed_scale,
    speed_scale,
    write_metrics,
)
from homeokinesis.analysis.metrics.thresholds import (
    AFTER_WINDOW_STEPS,
    AREA_GROWTH_STEPS,
    CHATTER_MAX,
    END_FRACTION,
    ENTANGLE_MAX_GAP_STEPS,
    ENTANGLE_MIN_STEPS,
    FLIP_MAJORITY,
    JUMP_THRESHOLD,
    MIN_JUMP_STEPS,
    MIN_SIT_UP_STEPS,
    MODEL_OBSERVABLES,
    MODEL_THRESHOLDS,
    ONSET_THRESHOLD,
    ONSET_WINDOW_STEPS,
    RANGE_BINS,
    SATURATION_LEVEL,
    SATURATION_MOST,
    SIT_UP_THRESHOLD,
    SNAKE_OBSERVABLES,
    THRESHOLDS,
)

__all__ = [
    "AFTER_WINDOW_STEPS",
    "AREA_GROWTH_STEPS",
    "CHATTER_MAX",
    "DEAD_MOTION",
    "END_FRACTION",
    "ENTANGLE_MAX_GAP_STEPS",
    "ENTANGLE_MIN_STEPS",
    "FLIP_MAJORITY",
    "HULL_DIRECTIONS",
    "JUMP_THRESHOLD",
    "MIN_JUMP_STEPS",
    "MIN_SIT_UP_STEPS",
    "MODEL_OBSERVABLES",
    "MODEL_THRESHOLDS",
    "OFF_FLOOR_MARGIN",
    "ONSET_THRESHOLD",
    "ONSET_WINDOW_STEPS",
    "RANGE_BINS",
    "SATURATION_LEVEL",
    "SATURATION_MOST",
    "SIT_UP_THRESHOLD",
    "SNAKE_OBSERVABLES",
    "THRESHOLDS",
    "activity",
    "agent_shape",
    "compute_metrics",
    "convex_hull",
    "diag_mean",
    "end_motion",
    "episodes",
    "flip_fraction",
    "hull_area",
    "hull_area_growth",
    "joint_speed",
    "last_quiet_step",
    "model_joint_speed",
    "model_metric_columns",
    "model_metrics",
    "model_run_metrics",
    "motion_onset_step",
    "offdiag_mean_abs",
    "onset_windows",
    "path_length",
    "phase_means",
    "polygon_area",
    "position_speed",
    "range_visited",
    "saturation_fraction",
    "self_coupling_dominant_fraction",
    "snake_speed_scale",
    "speed_scale",
    "write_metrics",
]
