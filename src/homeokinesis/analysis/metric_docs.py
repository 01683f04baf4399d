"""One line of definition per metric of ``metrics.json``, for reports and tables.

Taken from the docstrings and constants of :mod:`homeokinesis.analysis.metrics` and
:mod:`homeokinesis.analysis.stamper` (and the metrics sections of docs/snake.md,
stamper.md and model-files.md); where a metric changes there, change it here. Names are
dotted paths into an agent's metrics (nested dicts joined with dots:
``c_diag_mean.after_onset``, ``param_abs_max.C``); ``run.*``, ``thresholds.*`` and
``entanglement.PAIR.*`` are the run-level sections. A ``*`` stands for one name chosen
by the run (a joint, a warning, an agent pair).

A test lists every metric the analysis writes that has no entry here.
"""

from __future__ import annotations

import fnmatch

_PHASES = {
    "before_onset": "averaged over the params rows before the motion onset (all rows "
    "without an onset)",
    "after_onset": "averaged over the params rows with onset <= step < onset + "
    "AFTER_WINDOW_STEPS (10 000 steps); null without an onset",
    "end": "averaged over the last END_FRACTION (10 %, rounded up) of the params rows",
}
_CA_STATS = {
    "c_diag_mean": "Mean of the diagonal entries C_ii of the controller matrix per params row",
    "c_offdiag_mean_abs": "Mean |C_ij| off the diagonal of the controller matrix per params row",
    "a_offdiag_mean_abs": "Mean |A_ij| off the diagonal of the world model per params row",
}
_STAMPER_AMPLITUDE = (
    "the oscillation amplitude (half the peak-to-peak range of an IR sensor over the "
    "OSC_WINDOW_S = 1 s window from a step, the larger of the two sensors)"
)
_PHASE_NAMES = {
    "corner": "the first scripted move (into the corner)",
    "back": "the second scripted move (pulled back)",
}

#: Metrics of one agent (``metrics.json["agents"][prefix]``).
AGENT_METRICS: dict[str, str] = {
    # every agent
    "robot": "The agent's body: snake, stamper, model (an MJCF file) or another robot's name.",
    "n_sensors": "Number of sensor channels x the controller reads.",
    "n_motors": "Number of motor channels y the controller sends.",
    "E_median": "Median over the logged rows of the controller's error E = v^T v (paper "
    "eqs. 8, 11), rows without a finite E (before the first learning step) skipped; null "
    "where the rule logs no E.",
    "saturation_fraction": "Per motor i, the share of logged rows with |y_i| > "
    "SATURATION_LEVEL (0.99).",
    "saturation_fraction_max": "The most saturated motor's share of logged rows with |y_i| > "
    "SATURATION_LEVEL (0.99): the largest entry of saturation_fraction.",
    "saturation_fraction_mean": "Share of the (logged row, motor) pairs with |y_i| > "
    "SATURATION_LEVEL (0.99): the mean of saturation_fraction. Above SATURATION_MOST (50 %) "
    "the run's summary says it saturates most of the time.",
    "chatter_fraction": "Share of the (step, motor) pairs in which the motor value changes "
    "sign with a jump larger than CHATTER_JUMP (1): y_i(t-1) y_i(t) < 0 and |y_i(t) - "
    "y_i(t-1)| > 1, over consecutive steps; target under CHATTER_MAX (5 %), above it the "
    "summary warns. Null when log_every > 1.",
    "chatter_fraction_max": "The most chattering motor's share of steps with such a jump "
    "across zero (see chatter_fraction).",
    "chatter_motor": "The name of the most chattering motor (its channel name); null when "
    "no motor chatters.",
    "chatter_fraction_note": "Why chatter_fraction was not computed.",
    "mujoco_resets": "How often MuJoCo reset the simulation (unstable physics: it resets the "
    "state and warns), from the signals column mujoco_resets; 0 when the run logs none. "
    "Every behaviour metric leaves out the rows at which a reset happened, and every "
    "difference (speed, path step, sign change, window) across one.",
    "mujoco_reset_first_step": "The first logged step by which MuJoCo had reset the "
    "simulation; null without a reset.",
    "flip_fraction": "Share of consecutive row pairs in which more than FLIP_MAJORITY (half) "
    "of the motors change sign (y_i(t) y_i(t+1) < 0): the period-2 regime of a negative "
    "det L that the paper warns of. Null when log_every > 1.",
    "flip_fraction_note": "Why flip_fraction was not computed.",
    "nonfinite_params": "Number of params rows in which any of the agent's logged parameters "
    "is NaN or infinite; null without a params stream.",
    "param_abs_max.C": "Largest |C_ij| of the controller matrix over the finite logged "
    "params rows; null where C is not logged.",
    "param_abs_max.A": "Largest |A_ij| of the world model over the finite logged params "
    "rows; null where A is not logged.",
    "param_abs_max": "Largest |entry| of C and A over the logged params rows; null without "
    "a params stream.",
    # the snake (and, for the onset and activity, a model file)
    "motion_onset_step": "Motion onset, control step: with a(t) = mean over the actuated "
    "joints of |joint speed| / top speed (a model file: from the logged joint positions, / "
    "model.speed) and m(k) the mean of a over the ONSET_WINDOW_STEPS (100) steps from k, a "
    "window is active when m > ONSET_THRESHOLD (0.15); the onset is the first step from "
    "which every window stays active for ONSET_STRETCH_STEPS (1 000 steps, 10 s at 10 ms) or "
    "to the end of the run if it ends sooner. Null without such a stretch.",
    "last_quiet_step": "The step after the last quiet window (m <= 0.15, see "
    "motion_onset_step): from then on every window stays active to the end of the run "
    "(the motion onset's meaning before; a quiet spell late in a run moves it there). Null "
    "if the last window is quiet.",
    "active_fraction": "Share of the 100-step windows that are active (the stamper: that "
    "rock, amplitude above OSC_THRESHOLD 0.1), rows at MuJoCo resets left out.",
    "end_active_fraction": "Share of the windows starting in the last DEAD_WINDOW_STEPS "
    "(5 000) steps that are active (the whole run if shorter).",
    "dead": "True when no window in the last DEAD_WINDOW_STEPS (5 000) steps is active: the "
    "actuated joints (the stamper: its rocking) stopped moving; the summary warns. For a "
    "model file: when none of its actuated joints moved more than DEAD_MOTION (0.01 rad or "
    "m) over those steps (end_motion_max), however slowly it moved.",
    "end_motion_max": "A model file's largest range of motion (max - min) of one actuated "
    "joint over the last DEAD_WINDOW_STEPS steps, rad or m.",
    "motion_onset_note": "Why motion_onset_step was not computed.",
    "c_self_coupling_dominant_fraction": "From the motion onset on, the share of (row i, "
    "params row) pairs in which |C_ii| is strictly the largest |entry| of row i of C, "
    "averaged over the rows i; null without an onset.",
    "highest_segment_altitude_max": "Largest height of the highest segment centre "
    "(altitude_max) over the run, m (lying flat 0.1, one segment upright 0.5).",
    "lowest_segment_altitude_max": "Largest height of the lowest segment centre "
    "(altitude_min) over the run, m: above 0.5 the whole snake is in the air.",
    "sit_up_count": "Number of sit-ups: maximal runs of at least MIN_SIT_UP_STEPS (10) steps "
    "in which the posture, highest minus lowest segment centre height, exceeds "
    "SIT_UP_THRESHOLD (0.3 m).",
    "jump_count": "Number of jumps: maximal runs of at least MIN_JUMP_STEPS (2) steps with "
    "the lowest segment centre above JUMP_THRESHOLD (0.5 m), the whole snake in the air "
    "(paper Fig. 8).",
    "center_path_length": "Length of the centre's horizontal track, the sum of |delta (x, y)| "
    "between consecutive finite rows, m.",
    "center_area_covered": "Area of the convex hull of the centre's horizontal track over "
    "the whole run, m^2.",
    "center_area_growth": "Hull area of the centre's track up to each of AREA_GROWTH_STEPS "
    "(10k, 20k, 50k, 100k, 165k, 200k steps) that the run reaches and up to its last "
    "step: a list of {step, area (m^2)}.",
    "center_area_10000": "Hull area of the centre's track up to step 10 000, m^2; null for "
    "a shorter run.",
    "center_area_165000": "Hull area of the centre's track up to step 165 000, m^2; null "
    "for a shorter run.",
    # a model file (any body)
    # a Gymnasium environment's agent (robots/gym/world.py: gym_metrics); rewards are logged only
    "episodes": "Episodes begun in the logged steps: the first, plus one per reset.",
    "resets": "Resets of the environment: episodes that ended (terminated or truncated).",
    "episode_length_mean": "Mean length of the completed episodes, control steps (null if "
    "none completed, or if not every step was logged).",
    "episode_return_mean": "Mean sum of the rewards over the completed episodes (the "
    "rewards are logged, never used by the controller).",
    "reward_total": "Sum of the rewards over every logged step (times log_every).",
    "reward_per_step": "Mean reward per logged step.",
    "root_displacement": "Horizontal distance of the root body (the root of the tree that "
    "holds the actuated joints, meta.json root_body) from its first to its last logged "
    "position, m; null for a root that cannot move (no free or slide root joint).",
    "root_path_length": "Length of the root body's horizontal track, the sum of its "
    "horizontal steps (none across a MuJoCo reset), m; null for a root that cannot move.",
    "root_area_covered": "Area of the convex hull of the root body's horizontal track, m^2; "
    "null for a root that cannot move horizontally.",
    "root_max_distance": "Largest horizontal distance of the root body from its start, m; "
    "null for a root that cannot move horizontally.",
    "root_height": "Mean, min and max height of the root body, m; null for a fixed-base "
    "robot (no free or slide root joint: no posture metrics).",
    "root_height.mean": "Mean height of the root body (root_z) over the logged rows, m.",
    "root_height.min": "Lowest height of the root body (root_z), m.",
    "root_height.max": "Highest height of the root body (root_z), m.",
    "upside_down_fraction": "Share of logged rows in which the root body's z axis points "
    "down (root_up < 0); target for quadrupeds under 30 %; null for a fixed-base robot.",
    "off_floor_fraction": "Share of logged rows with the root body above its lying height "
    "(meta.json root_lying_height); null where that is not recorded or for a fixed-base "
    "robot.",
    "joint_range_visited.*": "Share of this actuated joint's range visited: the range split "
    "into RANGE_BINS (20) equal bins, the share of bins holding a logged position.",
    "joint_range_visited_mean": "Mean over the actuated joints with a range of the share of "
    "the range visited (RANGE_BINS = 20 bins).",
    "joint_range_visited_min": "Smallest over the actuated joints with a range of the share "
    "of the range visited (RANGE_BINS = 20 bins).",
    "joint_range_visited": "Per actuated joint with a range, the share of its range visited "
    "(RANGE_BINS = 20 bins); empty when no joint has a range.",
    "mujoco_warnings.*": "How often MuJoCo raised this warning during the run "
    "(mujoco_warnings.json).",
    "mujoco_warnings": "MuJoCo's warning counters of the run (mujoco_warnings.json); empty "
    "when none.",
    "mujoco_warnings_total": "Sum of MuJoCo's warning counters of the run.",
    # the stamper
    "oscillation_onset_step": f"Rocking onset, control step: the first step from which "
    f"{_STAMPER_AMPLITUDE} stays above OSC_THRESHOLD (0.1) for ONSET_STRETCH_STEPS (1 000 "
    f"steps), or up to the first scripted move if that comes sooner; null without such a "
    f"stretch in free space.",
    "last_quiet_oscillation_step": "The step after which the oscillation amplitude stays "
    "above 0.1 up to the first scripted move (the end in free space): the rocking onset's "
    "meaning before; the rocking statistics are taken from it; null if the phase ends calm.",
    "phase_onsets": "Per phase between scripted moves (free space, then after each move), "
    "the step after which the oscillation amplitude stays above 0.1 to the phase's end "
    "(the phase's last quiet step); null where a phase ends calm.",
    "event_steps": "First logged step of each phase after a scripted move (move_body event).",
    "dominant_frequency": "Peak frequency of the IR sensors' summed power spectrum (mean "
    "removed, Hann window) from last_quiet_oscillation_step to the first move, Hz; null "
    "without it.",
    "rocking_amplitude": "Median oscillation amplitude (IR value units, values in [0, 1]) "
    "from last_quiet_oscillation_step to the first move; rocking means above 0.1.",
    "rocking_tilt_x_amplitude": "Half the 5-95 percentile range of the trunk's roll "
    "(tilt_x) from last_quiet_oscillation_step to the first move, rad.",
    "rocking_tilt_y_amplitude": "Half the 5-95 percentile range of the trunk's pitch "
    "(tilt_y) from last_quiet_oscillation_step to the first move, rad.",
    "displacement": "Horizontal distance of the trunk from its start to where it is at the "
    "first scripted move (the end of free space), m.",
    "displacement_whole_run": "Horizontal distance of the trunk from the first to the last "
    "logged row, m (the scripted moves included).",
    "trunk_path_length": "Length of the trunk's horizontal track in free space (start to "
    "the first move), m.",
    "eigenfrequency": "The body's free-swing characterisation from meta.json.",
    "eigenfrequency.roll_hz": "Free-swing eigenfrequency of the trunk's roll (tilted 0.2 rad "
    "and released, pole held, controller off; mean rate of zero crossings), Hz.",
    "eigenfrequency.pitch_hz": "Free-swing eigenfrequency of the trunk's pitch (tilted "
    "0.2 rad and released, pole held, controller off; mean rate of zero crossings), Hz.",
    "eigenfrequency.damping_ratio_roll": "Damping ratio of the free roll swing, from the "
    "mean logarithmic decrement of its successive maxima.",
    "eigenfrequency.damping_ratio_pitch": "Damping ratio of the free pitch swing, from the "
    "mean logarithmic decrement of its successive maxima.",
    "frequency_ratio": "dominant_frequency divided by the nearest free-swing eigenfrequency "
    "(roll or pitch, nearest on a log scale).",
    "c_rocking_mean": "Mean controller matrix C over the params rows from "
    "last_quiet_oscillation_step to the first move (rows: motors, columns: sensors).",
    "c_row_difference_share": "Per row i of c_rocking_mean: |C_i0 - C_i1| / (|C_i0 - C_i1| + "
    "|C_i0 + C_i1|); 1 = driven by the difference of the two sensors, 0 = by their sum.",
    "sensor_mean": "Mean sensor vector x at the params rows from last_quiet_oscillation_step "
    "to the first move.",
    "mean_Cx": "Mean of C x at the params rows from last_quiet_oscillation_step to the first move.",
    "mean_h": "Mean controller bias h at the params rows from last_quiet_oscillation_step "
    "to the first move.",
    "mean_z": "Mean of z = C x + h, the neurons' input, at the params rows from "
    "last_quiet_oscillation_step to the first move.",
    "c_abs_mean_first_100": "Mean |C_ij| over the first 10 params rows (the first 100 steps "
    "at param_log_every = 10).",
    "c_abs_mean_at_onset": "Mean |C_ij| in the last params row before last_quiet_oscillation_step.",
}
for _stat, _text in _CA_STATS.items():
    AGENT_METRICS[_stat] = f"{_text}, averaged before onset, after onset and at the end."
    for _phase, _where in _PHASES.items():
        AGENT_METRICS[f"{_stat}.{_phase}"] = f"{_text}, {_where}."
for _label, _move in _PHASE_NAMES.items():
    AGENT_METRICS[f"calm_steps_after_{_label}"] = (
        f"Steps after {_move} with the oscillation amplitude at or below 0.1, before the "
        f"re-onset (to the end of the phase without one)."
    )
    AGENT_METRICS[f"reonset_step_after_{_label}"] = (
        f"The step after which the oscillation amplitude stays above 0.1 from {_move} up to "
        f"the next move or the end; null if the phase ends calm."
    )
    AGENT_METRICS[f"reonset_delay_after_{_label}"] = (
        f"reonset_step_after_{_label} minus the step of {_move}, control steps."
    )
    AGENT_METRICS[f"distance_moved_after_{_label}"] = (
        f"Horizontal distance of the trunk from where {_move} put it to where it is at the "
        f"end of that phase, m."
    )

#: ``metrics.json["run"]``.
RUN_METRICS: dict[str, str] = {
    "run.rows": "Number of logged signal rows.",
    "run.first_step": "Control step of the first logged row.",
    "run.last_step": "Control step of the last logged row.",
    "run.log_every": "Control steps per logged signal row.",
    "run.param_log_every": "Control steps per logged params row.",
    "run.control_interval": "Time between two control steps, s.",
}

#: ``metrics.json["entanglement"][pair]`` (worlds with several agents).
ENTANGLEMENT_METRICS: dict[str, str] = {
    "entanglement.*.contact_episodes": "Meetings of the two agents: runs of steps in contact, "
    "gaps under ENTANGLE_MAX_GAP_STEPS (10) merged, however short.",
    "entanglement.*.longest_contact_steps": "Length of the longest meeting, control steps.",
    "entanglement.*.episodes": "Entanglements: meetings lasting at least ENTANGLE_MIN_STEPS "
    "(200 steps, 2 s at 10 ms).",
    "entanglement.*.total_steps": "Steps spent in entanglements.",
    "entanglement.*.longest_steps": "Length of the longest entanglement, control steps.",
    "entanglement.*.freed": "Entanglements that ended: followed by at least "
    "ENTANGLE_MAX_GAP_STEPS contact-free steps inside the log.",
    "entanglement.*.contact_fraction": "Share of logged rows with at least one contact "
    "between the two agents.",
}

#: ``metrics.json["thresholds"]``: the constants of the definitions above.
THRESHOLD_DOCS: dict[str, str] = {
    "thresholds.ONSET_THRESHOLD": "Motion onset: a window is active when the windowed mean "
    "of the joint speed / top speed is strictly above this.",
    "thresholds.ONSET_STRETCH_STEPS": "Motion and rocking onset: every window must stay "
    "active for this many control steps from the onset (10 s at 10 ms: longer than a noise "
    "burst or a fall's bounce, short against a run).",
    "thresholds.CHATTER_JUMP": "Chatter: a sign change of a motor counts when its jump "
    "|y(t) - y(t-1)| is strictly above this.",
    "thresholds.CHATTER_MAX": "Chatter: above this share of (step, motor) pairs the summary "
    "warns (the target is less).",
    "thresholds.SATURATION_MOST": "Saturation: above this share of saturated (row, motor) "
    "pairs the summary warns.",
    "thresholds.DEAD_WINDOW_STEPS": "Liveness: the body is dead when no window starting in "
    "the last this many steps is active.",
    "thresholds.ONSET_WINDOW_STEPS": "Motion onset: length of the sliding window, control steps.",
    "thresholds.AFTER_WINDOW_STEPS": "C/A statistics 'after onset' average the params rows "
    "with step in [onset, onset + this).",
    "thresholds.END_FRACTION": "C/A statistics 'end' average the last ceil(this * rows) "
    "params rows.",
    "thresholds.SIT_UP_THRESHOLD": "Sit-up: posture (altitude_max - altitude_min) strictly "
    "above this, m.",
    "thresholds.MIN_SIT_UP_STEPS": "Sit-up: an episode counts when it lasts at least this "
    "many control steps.",
    "thresholds.JUMP_THRESHOLD": "Jump: altitude_min strictly above this, m.",
    "thresholds.MIN_JUMP_STEPS": "Jump: an episode counts when it lasts at least this many "
    "control steps.",
    "thresholds.SATURATION_LEVEL": "Saturation: a motor value counts as saturated when |y_i| "
    "is strictly above this.",
    "thresholds.FLIP_MAJORITY": "Flip: a step pair counts when strictly more than this share "
    "of the motors change sign.",
    "thresholds.ENTANGLE_MIN_STEPS": "Entanglement: an episode of contact counts when it "
    "lasts at least this many steps.",
    "thresholds.ENTANGLE_MAX_GAP_STEPS": "Entanglement: contact-free gaps shorter than this "
    "many steps do not end an episode.",
    "thresholds.AREA_GROWTH_STEPS": "Steps at which the area covered by the centre's track "
    "is reported.",
    "thresholds.RANGE_BINS": "Joint range visited: bins per joint range.",
    "thresholds.OSC_WINDOW_S": "Stamper: window of the oscillation amplitude, s.",
    "thresholds.OSC_THRESHOLD": "Stamper: amplitude (IR value units) above which the body "
    "is said to rock.",
}

DEFINITIONS: dict[str, str] = {
    **AGENT_METRICS,
    **RUN_METRICS,
    **ENTANGLEMENT_METRICS,
    **THRESHOLD_DOCS,
}

#: Key metrics of a robot whose registry entry names none: the generic ones.
GENERIC_KEY_METRICS = ("E_median", "flip_fraction", "saturation_fraction_max", "param_abs_max.C")

_PATTERNS = [k for k in DEFINITIONS if "*" in k]


def definition(name: str) -> str | None:
    """The definition of a dotted metric name, or None when none is recorded.

    Args:
        name: an agent metric (``c_diag_mean.end``, ``joint_range_visited.hip``) or a
            run-level one (``run.rows``, ``thresholds.JUMP_THRESHOLD``,
            ``entanglement.snake0-snake1.episodes``).
    """
    if name in DEFINITIONS:
        return DEFINITIONS[name]
    for pattern in _PATTERNS:
        if fnmatch.fnmatchcase(name, pattern):
            return DEFINITIONS[pattern]
    return None


def key_metrics(robot: str | None) -> tuple[str, ...]:
    """The dotted names of the metrics a sweep shows for an agent of kind ``robot``: its
    registry entry's summary columns (worlds/registry.py), else the generic ones."""
    from homeokinesis.errors import ConfigError
    from homeokinesis.worlds.registry import robot_entry

    try:
        summary = robot_entry(str(robot)).summary
    except ConfigError:
        return GENERIC_KEY_METRICS
    return tuple(key for _, key in summary) or GENERIC_KEY_METRICS
