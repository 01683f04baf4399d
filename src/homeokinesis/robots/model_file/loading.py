"""Reading a model file: its SHA-256, its spec (unnamed elements named, the deprecated
``settotalmass`` honoured), its compile alone, and what the compiled model holds that the
wiring starts from: the start keyframe, the root body and the joints the actuators move."""

from __future__ import annotations

import hashlib
import math
import warnings
from pathlib import Path

import mujoco

from homeokinesis.errors import ConfigError
from homeokinesis.robots.model_file.constants import _HINGE, _JOINT_TRN, _SLIDE


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of an MJCF file that exists and ends in ``.xml``.

    Raises:
        ConfigError: the file does not exist, is a folder or is not a ``.xml`` file.
    """
    path = Path(path)
    text = str(path)
    shown = text if len(text) < 200 and text.isprintable() else repr(text[:200])
    try:
        if not path.exists():
            raise ConfigError(f"body.path: {shown} does not exist")
        if not path.is_file():
            raise ConfigError(f"body.path: {shown} is not a file")
        if path.suffix.lower() != ".xml":
            raise ConfigError(
                f"body.path: {shown} is not an MJCF model file (expected a .xml file)"
            )
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except (OSError, ValueError) as exc:  # a name too long, a NUL, no permission
        raise ConfigError(f"body.path: {shown} cannot be read: {_one_line(exc)}") from None


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def load_spec(path: str | Path) -> mujoco.MjSpec:
    """Parse the file into a spec, name its unnamed elements and honour settotalmass.

    Raises:
        ConfigError: the file is not valid MJCF.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise ConfigError(f"body.path: {path} is not valid MJCF: {_one_line(exc)}") from None
    _name_unnamed(spec)
    _apply_total_mass(spec, path)
    return spec


def _name_unnamed(spec: mujoco.MjSpec) -> None:
    """Give every unnamed actuator, sensor, joint and body a name (the package docstring)."""
    taken = {a.name for a in spec.actuators if a.name}
    for i, a in enumerate(spec.actuators):
        if not a.name:
            name = a.target if a.target and a.target not in taken else f"actuator{i}"
            while name in taken:
                name += "_"
            a.name = name
            taken.add(name)
    taken = {s.name for s in spec.sensors if s.name}
    for i, s in enumerate(spec.sensors):
        if not s.name:
            name = f"sensor{i}"
            while name in taken:
                name += "_"
            s.name = name
            taken.add(name)
    taken = {j.name for j in spec.joints if j.name}
    for i, j in enumerate(spec.joints):
        if not j.name:
            name = f"joint{i}"
            while name in taken:
                name += "_"
            j.name = name
            taken.add(name)
    bodies = [b for b in spec.bodies if b.name != "world"]
    taken = {b.name for b in bodies if b.name}
    for i, b in enumerate(bodies):
        if not b.name:
            name = f"body{i + 1}"
            while name in taken:
                name += "_"
            b.name = name
            taken.add(name)


def _compile_alone(spec: mujoco.MjSpec, path: str | Path) -> mujoco.MjModel:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return spec.compile()
    except ValueError as exc:
        raise ConfigError(f"body.path: MuJoCo cannot compile {path}: {_one_line(exc)}") from None


def _apply_total_mass(spec: mujoco.MjSpec, path: str | Path) -> None:
    """Replace the deprecated compiler settotalmass by scaled masses and densities.

    Attaching ignores the child's settotalmass (a whole-model setting), so the masses it
    asks for are written into the geoms and bodies: mass and inertia scale with density.
    """
    total = spec.compiler.settotalmass
    if not total > 0:
        return
    spec.compiler.settotalmass = -1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        probe = mujoco.MjSpec.from_file(str(path))
    probe.compiler.settotalmass = -1.0
    model = _compile_alone(probe, path)
    now = float(model.body_mass.sum())
    if not now > 0:
        return
    k = total / now
    for g in spec.geoms:
        if math.isnan(g.mass):
            g.density = g.density * k
        else:
            g.mass = g.mass * k
    for b in spec.bodies:
        if b.name != "world" and b.explicitinertial:
            b.mass = b.mass * k
            b.inertia = [v * k for v in b.inertia]
            b.fullinertia = [v * k for v in b.fullinertia]


def _keyframe(m: mujoco.MjModel, choice: str, path: str) -> int | None:
    """The index of the keyframe ``body.keyframe`` names (the package docstring), or None."""
    names = [m.key(k).name for k in range(m.nkey)]
    if choice == "none":
        return None
    if choice == "auto":
        return names.index("home") if "home" in names else None
    if choice in names:
        return names.index(choice)
    if choice.isdigit() and int(choice) < m.nkey:
        return int(choice)
    shown = ", ".join(f"{k} ({n or 'unnamed'})" for k, n in enumerate(names)) or "none"
    raise ConfigError(
        f"body.keyframe = {choice!r}: {Path(path).name} has no such keyframe; choose 'auto', "
        f"'none', or one of its keyframes by name or index: {shown}"
    )


def _moved_bodies(m: mujoco.MjModel, i: int) -> list[int]:
    """The bodies actuator ``i`` acts on: its joint's, its tendon's joints' and sites'
    bodies, its site's body or its body."""
    trn, t = int(m.actuator_trntype[i]), int(m.actuator_trnid[i, 0])
    if t < 0:
        return []
    if trn in _JOINT_TRN:
        return [int(m.jnt_bodyid[t])]
    if trn == int(mujoco.mjtTrn.mjTRN_TENDON):
        out = []
        for w in range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t])):
            kind, obj = int(m.wrap_type[w]), int(m.wrap_objid[w])
            if kind == int(mujoco.mjtWrap.mjWRAP_JOINT):
                out.append(int(m.jnt_bodyid[obj]))
            elif kind == int(mujoco.mjtWrap.mjWRAP_SITE):
                out.append(int(m.site_bodyid[obj]))
        return out
    if trn in (int(mujoco.mjtTrn.mjTRN_SITE), int(mujoco.mjtTrn.mjTRN_SLIDERCRANK)):
        return [int(m.site_bodyid[t])]
    return [t]


def _root_body(m: mujoco.MjModel, choice: str, path: str) -> int:
    """``body.root`` if given, else the top body (a child of the world) of the tree that
    most actuators act on (a loose object in the scene is not the robot)."""
    tops = [b for b in range(1, m.nbody) if m.body_parentid[b] == 0]
    if not tops:
        raise ConfigError(f"body.path: {path} has no bodies")
    if choice:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, choice)
        if b < 0:
            names = ", ".join(m.body(t).name for t in tops)
            raise ConfigError(
                f"body.root = {choice!r}: {Path(path).name} has no such body; its top bodies "
                f"are: {names}"
            )
        return b
    votes: dict[int, int] = {}
    for i in range(m.nu):
        for b in set(int(m.body_rootid[b]) for b in _moved_bodies(m, i) if b > 0):
            votes[b] = votes.get(b, 0) + 1
    if votes:
        return max(tops, key=lambda b: (votes.get(b, 0), -b))
    moving = [b for b in tops if m.body_jntnum[b] > 0]
    return moving[0] if moving else tops[0]


def _actuated_joints(m: mujoco.MjModel) -> list[int]:
    """Ids of the hinge and slide joints that actuators drive, in actuator order, once."""
    out: list[int] = []
    for i in range(m.nu):
        if int(m.actuator_trntype[i]) in _JOINT_TRN:
            j = int(m.actuator_trnid[i, 0])
            if int(m.jnt_type[j]) in (_HINGE, _SLIDE) and j not in out:
                out.append(j)
    return out


def _moved_joints(m: mujoco.MjModel) -> list[int]:
    """Ids of the hinge and slide joints the actuators move, whatever they drive: a
    joint's own, a fixed tendon's joints, and the joints between a spatial tendon's or a
    site's bodies and their tree's top (the muscles' joints): :func:`_actuated_joints`
    first, then the others in id order. What the generic metrics judge liveness on."""
    out = _actuated_joints(m)
    more: set[int] = set()
    for i in range(m.nu):
        trn, t = int(m.actuator_trntype[i]), int(m.actuator_trnid[i, 0])
        if trn in _JOINT_TRN or t < 0:
            continue
        bodies = _moved_bodies(m, i)
        if trn == int(mujoco.mjtTrn.mjTRN_TENDON):
            wraps = range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t]))
            joint = [int(m.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT) for w in wraps]
            more.update(int(m.wrap_objid[w]) for w, j in zip(wraps, joint) if j)
            if all(joint):
                bodies = []  # a fixed tendon moves its own joints only
        for b in bodies:
            while b > 0:
                for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b] + m.body_jntnum[b])):
                    more.add(j)
                b = int(m.body_parentid[b])
    extra = sorted(j for j in more if j not in out and int(m.jnt_type[j]) in (_HINGE, _SLIDE))
    return out + extra
