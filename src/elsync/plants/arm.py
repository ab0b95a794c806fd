"""Robot manipulators (paper Section 3.1): serial arms with revolute joints, in joint space
(eq. 52) and in operational space.

Joint space: ``Mq(q) q̈ + Cq(q, q̇) q̇ + dq(q̇) + gq(q) = τq`` with ``dq = Fv q̇ + Fs sgn(q̇)``
(eq. 55). ``Mq`` is the sum over the bodies of ``m Jvᵀ Jv + Jωᵀ R I Rᵀ Jω``; ``Cq`` comes from
its Christoffel symbols and ``gq = ∂V/∂q`` by exact AD (the route of
:meth:`ELPlant.from_lagrangian`). Remark 2: the static friction ``Fs sgn(q̇)`` does not satisfy
Assumption 1, so the plant's ``D`` is the viscous ``Fv`` only and the static term is a separate
force (:meth:`Arm.static_friction`) that the plant feels and a control model may compensate.

Operational space (eqs. 53, 54): ``x = f(q)`` (position, and roll–pitch–yaw of the tool
relative to a fixed orientation, or a subset such as the planar arm's 2-D position),
``J = ∂f/∂q``, ``J̇`` by ``jtimes``, and
``Mx = J⁻ᵀ Mq J⁻¹``, ``Cx = J⁻ᵀ (Cq − Mq J⁻¹ J̇) J⁻¹``, ``dx = J⁻ᵀ dq``, ``gx = J⁻ᵀ gq``,
``τq = Jᵀ τx``. Near singularities the operational mobility ``J Mq⁻¹ Jᵀ`` is damped by ``λ² I``
and ``J⁻¹`` replaced by the dynamically consistent inverse ``J# = Mq⁻¹ Jᵀ Mx``
(:class:`SingularityDamping`, :class:`OperationalSpace` for the whole model and its properties).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np

from elsync._arrays import is_finite_real
from elsync.errors import InputError
from elsync.plants import rotations
from elsync.plants.base import (
    ELPlant,
    Envelope,
    Expr,
    SignalInfo,
    _is_symbolic,
    christoffel_matrix,
    plant_functions,
)

SX = ca.SX
GRAVITY = (0.0, 0.0, -9.81)
OUTPUTS = ("x", "y", "z", "roll", "pitch", "yaw")
ORIENTATIONS = ("rpy", "quaternion")
# with orientation = "quaternion": the pose's components, and the velocity's (and the tangent
# errors') DOFs: the linear velocity, then the angular velocity about the base's axes
POSE_QUATERNION = ("x", "y", "z", "qw", "qx", "qy", "qz")
DOF_QUATERNION = ("x", "y", "z", "rx", "ry", "rz")


# ---- rigid-body kinematics ------------------------------------------------------------------
def rot_rpy(r: float, p: float, y: float) -> np.ndarray:
    """``Rz(y) Ry(p) Rx(r)``, URDF's fixed-axis roll–pitch–yaw."""
    return rotations.rpy_matrices(np.array([r, p, y]))


def axis_rotation(axis: np.ndarray, angle: SX) -> SX:
    """Rodrigues' rotation about the unit ``axis`` by ``angle`` (symbolic)."""
    k = np.asarray(axis, dtype=float)
    K = SX(np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]]))
    return SX.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def rpy_of(R: SX) -> SX:
    """Roll, pitch, yaw of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (singular at pitch = ±π/2)."""
    return ca.vertcat(ca.atan2(R[2, 1], R[2, 2]), ca.atan2(-R[2, 0], ca.sqrt(R[0, 0] ** 2 + R[1, 0] ** 2)),
                      ca.atan2(R[1, 0], R[0, 0]))  # fmt: skip


@dataclass(frozen=True)
class Body:
    """One rigid body of the chain, rigidly attached to the frame of joint ``joint`` (−1: the
    base): ``com`` and ``inertia`` (about the centre of mass) in that joint's frame."""

    joint: int
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    scale: SX | None = None  # (a symbol multiplying mass and inertia: an Arm's mass_symbols)

    def in_axes(self, R: SX) -> tuple[float | SX, SX]:
        """``(m, R I Rᵀ)``, the mass and the inertia in the axes of ``R``, each times ``scale``
        where the body has one (the product ``R I Rᵀ`` itself the numbers', which the
        energies and Newton–Euler then share)."""
        m, I = self.mass, R @ SX(self.inertia) @ R.T  # noqa: E741
        if self.scale is None:
            return m, I
        return (m * self.scale if m else m), (self.scale * I if np.any(self.inertia) else I)


@dataclass(frozen=True)
class Chain:
    """A serial chain of revolute joints: ``origins[i]`` is the 4×4 pose of joint ``i``'s frame
    in joint ``i−1``'s frame (the base's for ``i = 0``) at ``q_i = 0``, ``axes[i]`` its unit
    axis in its own frame, ``tool`` the tip frame in the last joint's frame."""

    names: tuple[str, ...]
    origins: tuple[np.ndarray, ...]
    axes: tuple[np.ndarray, ...]
    bodies: tuple[Body, ...]
    tool: np.ndarray
    gravity: np.ndarray = field(default_factory=lambda: np.array(GRAVITY))
    efforts: tuple[float, ...] = ()  # the joints' effort limits [N m] (URDF <limit effort>), if given

    @property
    def n(self) -> int:
        return len(self.names)

    def frames(self, q: SX) -> list[tuple[SX, SX]]:
        """``(R, p)`` of each joint frame in the base frame, then of the tool frame."""
        R, p = SX.eye(3), SX.zeros(3)
        out = []
        for i in range(self.n):
            T = self.origins[i]
            p = p + R @ SX(T[:3, 3])
            R = R @ SX(T[:3, :3]) @ axis_rotation(self.axes[i], q[i])
            out.append((R, p))
        out.append((R @ SX(self.tool[:3, :3]), p + R @ SX(self.tool[:3, 3])))
        return out

    def rnea(self, q: SX, qd: SX, qdd: SX, *, gravity: bool) -> SX:
        """Recursive Newton–Euler: ``τ = Mq q̈ + Cq(q, q̇) q̇ + gq`` of the chain's bodies (``gq``
        only with ``gravity``; the motors' armature is the :class:`Arm`'s), in the base frame.
        O(n): what the loops use for ``Mq a`` and ``Cq y`` products."""
        frames = self.frames(q)
        z = [frames[i][0] @ SX(self.axes[i]) for i in range(self.n)]
        w, dw = SX.zeros(3), SX.zeros(3)
        acc = -SX(self.gravity) if gravity else SX.zeros(3)  # the base accelerates against gravity
        origin = SX.zeros(3)
        state = []  # (ω, ω̇, a of the joint origin) of each joint frame
        for i in range(self.n):
            R, p = frames[i]
            r = p - origin
            acc = acc + ca.cross(dw, r) + ca.cross(w, ca.cross(w, r))
            dw = dw + z[i] * qdd[i] + ca.cross(w, z[i] * qd[i])
            w = w + z[i] * qd[i]
            origin = p
            state.append((w, dw, acc))
        F, N = [SX.zeros(3) for _ in range(self.n)], [SX.zeros(3) for _ in range(self.n)]
        for b in self.bodies:
            if b.joint < 0:
                continue
            R, p = frames[b.joint]
            w, dw, acc = state[b.joint]
            r = R @ SX(b.com)
            m, Iw = b.in_axes(R)
            f = m * (acc + ca.cross(dw, r) + ca.cross(w, ca.cross(w, r)))
            F[b.joint] += f
            N[b.joint] += Iw @ dw + ca.cross(w, Iw @ w) + ca.cross(r, f)  # about the joint origin
        tau = SX.zeros(self.n)
        Fi, Ni = SX.zeros(3), SX.zeros(3)
        for i in reversed(range(self.n)):
            if i < self.n - 1:
                Ni = Ni + ca.cross(frames[i + 1][1] - frames[i][1], Fi)
            Fi, Ni = Fi + F[i], Ni + N[i]
            tau[i] = ca.dot(z[i], Ni)
        return tau

    def energies(self, q: SX, inertia: bool = True) -> tuple[SX, SX]:
        """``Mq(q)`` (from the bodies' linear and angular velocity Jacobians; zero without
        ``inertia``) and ``V(q)``."""
        frames = self.frames(q)
        # angular velocity Jacobian of joint i's frame: the world axes of joints 0..i
        world_axes = [frames[i][0] @ SX(self.axes[i]) for i in range(self.n)]
        M, V = SX.zeros(self.n, self.n), SX(0)
        for b in self.bodies:
            if b.mass == 0 and not np.any(b.inertia):
                continue
            R, p = (SX.eye(3), SX.zeros(3)) if b.joint < 0 else frames[b.joint]
            c = p + R @ SX(b.com)
            m, I = b.in_axes(R)  # noqa: E741
            if inertia:
                Jv = ca.jacobian(c, q)
                Jw = SX.zeros(3, self.n)
                for j in range(b.joint + 1):
                    Jw[:, j] = world_axes[j]
                M += m * (Jv.T @ Jv) + Jw.T @ I @ Jw
            V -= m * ca.dot(SX(self.gravity), c)
        return M, V


# ---- URDF -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class UrdfJoint:
    """A URDF ``<joint>``: ``origin`` its pose in the parent link's frame (4×4), ``axis`` in its
    own, ``effort`` the limit's peak torque (None where it gives none)."""

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    effort: float | None


@dataclass(frozen=True)
class UrdfInertial:
    """A link's ``<inertial>``: ``mass``, ``origin`` (the centre of mass frame, 4×4) and
    ``inertia`` about it (3×3)."""

    mass: float
    origin: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True)
class Urdf:
    joint_map: dict[str, UrdfJoint]
    link_map: dict[str, UrdfInertial | None]  # link name -> its inertial (None: a link of no mass)


def read_urdf(path: str | Path) -> Urdf:  # pragma: no mutate block
    """The joints and the links' inertials of a URDF file: the elements of the URDF XML
    specification (http://wiki.ros.org/urdf/XML) that the dynamics need (``origin``, ``axis``,
    ``limit effort``, ``inertial``), read with the standard library's XML parser (geometry and
    meshes are not read). A file that is not such XML is refused naming the element."""
    from xml.etree import ElementTree

    path = Path(path)
    if not path.is_file():
        raise InputError(f"urdf: no file {str(path)!r}")
    try:
        root = ElementTree.parse(path).getroot()
    except (ElementTree.ParseError, OSError) as exc:
        raise InputError(f"urdf: {path} is not well-formed XML ({exc})") from None
    if root.tag != "robot":
        raise InputError(f"urdf: {path} is not a URDF robot (its root element is <{root.tag}>, not <robot>)")

    def numbers(el, attr: str, default: Sequence[float], where: str) -> np.ndarray:
        text = None if el is None else el.get(attr)
        if text is None:
            return np.array(default, dtype=float)
        try:
            v = np.array([float(t) for t in text.split()])
        except ValueError:
            v = np.array([])
        if v.size != len(default):
            count = f"{len(default)} numbers" if len(default) > 1 else "a number"
            raise InputError(f"urdf: {where} of {path.name}: {attr}={text!r} is not {count}")
        return v

    def pose(el, where: str) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = rot_rpy(*numbers(el, "rpy", (0.0, 0.0, 0.0), where))
        T[:3, 3] = numbers(el, "xyz", (0.0, 0.0, 0.0), where)
        return T

    def named(el, kind: str) -> str:
        name = el.get("name")
        if not name:
            raise InputError(f"urdf: a <{kind}> of {path.name} has no name")
        return name

    links: dict[str, UrdfInertial | None] = {}
    for link in root.findall("link"):
        name, inertial = named(link, "link"), link.find("inertial")
        if name in links:
            raise InputError(f"urdf: {path.name} has two links named {name!r}")
        if inertial is None:
            links[name] = None
            continue
        where = f"link {name!r}"
        mass, moments = inertial.find("mass"), inertial.find("inertia")
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        if mass is None or mass.get("value") is None or moments is None or any(moments.get(k) is None for k in keys):
            raise InputError(f"urdf: {where} of {path.name}: an <inertial> needs <mass value=…> and <inertia> with "
                             "ixx, ixy, ixz, iyy, iyz, izz (the URDF specification)")  # fmt: skip
        m = float(numbers(mass, "value", (np.nan,), where)[0])
        ixx, ixy, ixz, iyy, iyz, izz = (float(numbers(moments, k, (0.0,), where)[0]) for k in keys)
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        links[name] = UrdfInertial(m, pose(inertial.find("origin"), where), inertia)
    joints: dict[str, UrdfJoint] = {}
    for joint in root.findall("joint"):
        name = named(joint, "joint")
        where = f"joint {name!r}"
        if name in joints:
            raise InputError(f"urdf: {path.name} has two joints named {name!r}")
        ends = {}
        for end in ("parent", "child"):
            el = joint.find(end)
            if el is None or el.get("link") not in links:
                got = "none" if el is None else repr(el.get("link"))
                raise InputError(f"urdf: {where} of {path.name}: its <{end} link=…> is {got}, not one of its links")
            ends[end] = el.get("link")
        limit = joint.find("limit")
        effort = None if limit is None or limit.get("effort") is None else float(numbers(limit, "effort", (0.0,),
                                                                                          where)[0])  # fmt: skip
        if effort is not None and not effort >= 0:  # (a limit of -1 clipped every torque and refused the figure)
            raise InputError(f"urdf: {where} of {path.name}: its <limit effort=…> is the joint's largest torque, a "
                             f"number ≥ 0 (0: no limit), got {limit.get('effort')!r}")  # fmt: skip
        axis = numbers(joint.find("axis"), "xyz", (1.0, 0.0, 0.0), where)  # (URDF's default axis: x)
        joints[name] = UrdfJoint(name, joint.get("type", ""), ends["parent"], ends["child"],
                                 pose(joint.find("origin"), where), axis, effort)  # fmt: skip
    return Urdf(joints, links)


def chain_from_urdf(path: str | Path, base: str | None = None, tip: str | None = None,
                    gravity: Sequence[float] = GRAVITY) -> Chain:  # fmt: skip  # pragma: no mutate block
    """The serial chain from ``base`` to ``tip`` of a URDF file (:func:`read_urdf`). Fixed
    joints are merged into the body they hang from; bodies hanging by fixed joints off the chain
    (a gripper, a sensor) are included; any other movable joint is refused."""
    path = Path(path)
    robot = read_urdf(path)
    joints = robot.joint_map
    parent_joint = {j.child: j for j in joints.values()}
    links = set(robot.link_map)
    if base is None:
        roots = [lk for lk in links if lk not in parent_joint]
        if len(roots) != 1:
            raise InputError(f"base: {path.name} has several root links ({', '.join(sorted(roots))}); name one")
        base = roots[0]
    if base not in links:
        raise InputError(f"base: no link {base!r} in {path.name}; links: {', '.join(sorted(links))}")
    if tip is None:
        leaves = [lk for lk in links if all(j.parent != lk for j in joints.values())]
        if len(leaves) != 1:
            raise InputError(f"tip: {path.name} has several leaf links ({', '.join(sorted(leaves))}); name one")
        tip = leaves[0]
    if tip not in links:
        raise InputError(f"tip: no link {tip!r} in {path.name}")
    path_joints = []
    link = tip
    while link != base:
        if link not in parent_joint:
            raise InputError(f"tip: link {tip!r} is not below base {base!r} in {path.name}")
        path_joints.append(parent_joint[link])
        link = parent_joint[link].parent
    path_joints.reverse()

    names, origins, axes, efforts = [], [], [], []
    frame_of: dict[str, tuple[int, np.ndarray]] = {base: (-1, np.eye(4))}  # link -> (joint, pose in its frame)
    for j in path_joints:
        k, T_parent = frame_of[j.parent]
        origin = T_parent @ j.origin  # in joint k's frame
        if j.type in ("revolute", "continuous"):
            names.append(j.name)
            origins.append(origin)
            efforts.append(j.effort if j.effort else np.inf)
            axis = np.asarray(j.axis, dtype=float)
            if not np.all(np.isfinite(axis)) or np.linalg.norm(axis) == 0:
                raise InputError(f"urdf: joint {j.name!r} of {path.name} has no direction (axis {axis.tolist()})")
            axes.append(axis / np.linalg.norm(axis))
            frame_of[j.child] = (len(names) - 1, np.eye(4))
        elif j.type == "fixed":
            frame_of[j.child] = (k, origin)
        else:
            raise InputError(f"urdf: joint {j.name!r} is {j.type}; elsync's arms have revolute joints only")
    if not names:
        raise InputError(f"urdf: no revolute joint between {base!r} and {tip!r}")
    tool = frame_of[tip][1]

    # everything else hangs by fixed joints from some link of the chain
    changed = True
    while changed:
        changed = False
        for j in joints.values():
            if j.parent in frame_of and j.child not in frame_of:
                if j.type != "fixed":
                    raise InputError(f"urdf: joint {j.name!r} ({j.type}) is off the chain {base!r} → {tip!r}; "
                                     "elsync takes serial arms")  # fmt: skip
                k, T_parent = frame_of[j.parent]
                frame_of[j.child] = (k, T_parent @ j.origin)
                changed = True
    bodies = []
    for name, (k, T) in frame_of.items():
        inertial = robot.link_map[name]
        if inertial is None:
            continue
        if not inertial.mass >= 0:
            raise InputError(f"urdf: link {name!r} of {path.name} has the mass {inertial.mass} (a mass is ≥ 0)")
        To, Ic = T @ inertial.origin, inertial.inertia
        if np.linalg.eigvalsh(0.5 * (Ic + Ic.T)).min() < -1e-12 * max(1.0, np.abs(Ic).max()):
            raise InputError(f"urdf: link {name!r} of {path.name} has an inertia that is not positive semidefinite")
        bodies.append(Body(k, float(inertial.mass), To[:3, 3].copy(), To[:3, :3] @ Ic @ To[:3, :3].T))
    return Chain(tuple(names), tuple(origins), tuple(axes), tuple(bodies), tool, np.asarray(gravity, float),
                 tuple(efforts))


def dh_urdf(name: str, table: Sequence[dict], base_link: str = "base_link", tool_link: str = "tool",
            source: str = "") -> str:  # fmt: skip
    """A URDF text for an arm given by standard Denavit–Hartenberg rows
    (``d, a, alpha``, mass ``m``, centre of mass ``r`` and inertia ``I = [Ixx, Iyy, Izz, Ixy,
    Iyz, Ixz]`` about it, both in DH frame i; the joint's limits ``qlim`` and peak torque
    ``tau_max``, and ``source``, a comment naming where the numbers come from). URDF rotates a
    joint after its fixed origin, DH before it, so link i's URDF frame is DH frame i−1 turned by
    θ_i: joint i's origin is ``Tz(d) Tx(a) Rx(α)`` of row i−1 and link i's inertial sits at
    ``Tz(d) Tx(a) Rx(α)`` of row i."""
    # pragma: no mutate block
    def fmt(v) -> str:
        return " ".join(repr(float(x)) for x in v)

    out = [f'<?xml version="1.0"?>\n<robot name="{name}">', f'  <link name="{base_link}"/>']
    if source:
        out.insert(1, f"  <!-- {source} -->")
    prev = base_link
    for i, row in enumerate(table):
        link = f"link{i + 1}"
        if i == 0:
            xyz, rpy = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        else:
            p = table[i - 1]
            xyz, rpy = (p["a"], 0.0, p["d"]), (p["alpha"], 0.0, 0.0)
        Rf = rot_rpy(row["alpha"], 0.0, 0.0)
        com = np.array([row["a"], 0.0, row["d"]]) + Rf @ np.asarray(row["r"], dtype=float)
        Ixx, Iyy, Izz, Ixy, Iyz, Ixz = row["I"]
        out += [
            f'  <joint name="joint{i + 1}" type="revolute">',
            f'    <parent link="{prev}"/>\n    <child link="{link}"/>',
            f'    <origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/>\n    <axis xyz="0 0 1"/>',
            f'    <limit lower="{row["qlim"][0]!r}" upper="{row["qlim"][1]!r}" effort="{row["tau_max"]!r}"'
            ' velocity="10"/>',
            "  </joint>",
            f'  <link name="{link}">\n    <inertial>',
            f'      <origin xyz="{fmt(com)}" rpy="{fmt((row["alpha"], 0.0, 0.0))}"/>',
            f'      <mass value="{float(row["m"])!r}"/>',
            f'      <inertia ixx="{Ixx!r}" ixy="{Ixy!r}" ixz="{Ixz!r}" iyy="{Iyy!r}" iyz="{Iyz!r}" izz="{Izz!r}"/>',
            "    </inertial>\n  </link>",
        ]  # fmt: skip
        prev = link
    last = table[-1]
    out += [f'  <joint name="{tool_link}_joint" type="fixed">',
            f'    <parent link="{prev}"/>\n    <child link="{tool_link}"/>',
            f'    <origin xyz="{fmt((last["a"], 0.0, last["d"]))}" rpy="{fmt((last["alpha"], 0.0, 0.0))}"/>',
            "  </joint>", f'  <link name="{tool_link}"/>', "</robot>", ""]  # fmt: skip
    return "\n".join(out)


# The Puma 560, standard DH: kinematics and link inertias of Corke and Armstrong-Hélouvry, "A search
# for consensus among model parameters reported for the PUMA 560 robot", ICRA 1994 (as in Corke's
# Robotics Toolbox, with the 26.45 in pedestal). The motors' rotor inertias are not part of a URDF:
# they enter as the armature Jm G² (they dominate the wrist: 0.19 kg m² against a link's 4e-5);
# joint friction from the motor values: Fv = B G², Fs = mean(|Tc|) |G|.
# Actuators: the maximum joint torques tau_max = 97.6, 186.4, 89.4, 24.2, 20.1, 21.3 N m (the URDF's
# <limit effort>), the figures used with this model in Robotics Toolbox teaching material and usually
# traced to Armstrong, Khatib and Burdick (1986); that primary table could not be checked here. At the
# gear ratios G above they ask 1.56, 1.73, 1.66, 0.318, 0.279, 0.278 N m of the motors.
_DEG = np.pi / 180
PUMA560_DH = (
    {"d": 26.45 * 0.0254, "a": 0.0, "alpha": np.pi / 2, "m": 0.0, "r": (0, 0, 0), "I": (0, 0.35, 0, 0, 0, 0),
     "qlim": (-160 * _DEG, 160 * _DEG), "B": 1.48e-3, "G": -62.6111, "Tc": (0.395, -0.435), "Jm": 200e-6,
     "tau_max": 97.6},
    {"d": 0.0, "a": 0.4318, "alpha": 0.0, "m": 17.4, "r": (-0.3638, 0.006, 0.2275),
     "I": (0.13, 0.524, 0.539, 0, 0, 0), "qlim": (-110 * _DEG, 110 * _DEG), "B": 0.817e-3, "G": 107.815,
     "Tc": (0.126, -0.071), "Jm": 200e-6, "tau_max": 186.4},
    {"d": 0.15005, "a": 0.0203, "alpha": -np.pi / 2, "m": 4.8, "r": (-0.0203, -0.0141, 0.070),
     "I": (0.066, 0.086, 0.0125, 0, 0, 0), "qlim": (-135 * _DEG, 135 * _DEG), "B": 1.38e-3, "G": -53.7063,
     "Tc": (0.132, -0.105), "Jm": 200e-6, "tau_max": 89.4},
    {"d": 0.4318, "a": 0.0, "alpha": np.pi / 2, "m": 0.82, "r": (0, 0.019, 0), "I": (1.8e-3, 1.3e-3, 1.8e-3, 0, 0, 0),
     "qlim": (-266 * _DEG, 266 * _DEG), "B": 71.2e-6, "G": 76.0364, "Tc": (11.2e-3, -16.9e-3), "Jm": 33e-6,
     "tau_max": 24.2},
    {"d": 0.0, "a": 0.0, "alpha": -np.pi / 2, "m": 0.34, "r": (0, 0, 0), "I": (0.3e-3, 0.4e-3, 0.3e-3, 0, 0, 0),
     "qlim": (-100 * _DEG, 100 * _DEG), "B": 82.6e-6, "G": 71.923, "Tc": (9.26e-3, -14.5e-3), "Jm": 33e-6,
     "tau_max": 20.1},
    {"d": 0.0, "a": 0.0, "alpha": 0.0, "m": 0.09, "r": (0, 0, 0.032), "I": (0.15e-3, 0.15e-3, 0.04e-3, 0, 0, 0),
     "qlim": (-266 * _DEG, 266 * _DEG), "B": 36.7e-6, "G": 76.686, "Tc": (3.96e-3, -10.5e-3), "Jm": 33e-6,
     "tau_max": 21.3},
)  # fmt: skip
PUMA560_SOURCE = ("Puma 560, standard DH: Corke and Armstrong-Helouvry, ICRA 1994 (kinematics, link inertias); "
                  "effort: the maximum joint torques used with this model in Robotics Toolbox teaching material, "
                  "usually traced to Armstrong, Khatib and Burdick 1986. "
                  "Generated by elsync.plants.arm.puma560_urdf().")
PUMA560_ARMATURE = tuple(r["Jm"] * r["G"] ** 2 for r in PUMA560_DH)
PUMA560_FRICTION = (tuple(r["B"] * r["G"] ** 2 for r in PUMA560_DH),
                    tuple(0.5 * (abs(r["Tc"][0]) + abs(r["Tc"][1])) * abs(r["G"]) for r in PUMA560_DH))  # fmt: skip


def puma560_urdf() -> str:  # pragma: no mutate block
    """The URDF of :data:`PUMA560_DH` (the shipped ``puma560.urdf``)."""
    return dh_urdf("puma560", PUMA560_DH, source=PUMA560_SOURCE)


def model_file(name: str) -> Path:  # pragma: no mutate block
    """Path of a URDF shipped with elsync (``puma560`` or ``puma560.urdf``, ``planar2``)."""
    folder = resources.files("elsync.plants").joinpath("models")
    shipped = sorted(p.name for p in folder.iterdir() if p.name.endswith(".urdf"))
    file = name if name.endswith(".urdf") else f"{name}.urdf"
    if file not in shipped:
        raise InputError(f"no shipped URDF named {name!r}; shipped: {', '.join(shipped)}")
    return Path(str(folder.joinpath(file)))


# ---- the plant ------------------------------------------------------------------------------
@dataclass(frozen=True)
class SingularityDamping:
    """Damping near singularities, scheduled as Nakamura and Hanafusa's damped least squares:
    with the manipulability ``w = |det J|``, ``λ² = lam_max² (1 − w/threshold)²`` when
    ``w < threshold``, else 0 (continuous with its slope at the threshold). It damps the
    operational mobility, ``Mx⁻¹ = J Mq⁻¹ Jᵀ + λ² I`` (:class:`OperationalSpace`), so that ``Mx``
    is the exact operational inertia away from singularities and stays bounded (``≤ 1/λ²``) at
    them. ``threshold = 0`` turns the damping off (the exact model)."""

    lam_max: float = 0.05
    threshold: float = 0.0

    def lam2(self, w: SX) -> SX:
        if self.threshold <= 0:
            return SX(0)
        return ca.if_else(w < self.threshold, self.lam_max**2 * (1 - w / self.threshold) ** 2, 0)


class Arm(ELPlant):
    """A serial arm in joint space, eq. (52), with friction (55) and its operational-space map.

    ``outputs`` picks the operational coordinates among ``x, y, z, roll, pitch, yaw`` of the tool
    (orientation relative to ``orientation_offset``, roll–pitch–yaw in radians, so that the
    working orientation sits away from the ±π wrap); there must be as many as joints (n = r).
    ``orientation = "quaternion"`` (a 6-DOF arm, all six outputs; Remark 3) makes the pose
    ``[p; q]``, the tool's position and unit quaternion relative to the offset
    (:data:`POSE_QUATERNION`), and the operational velocity ``[ṗ; ω]`` with ``ω`` the angular
    velocity about the offset frame's axes (:data:`DOF_QUATERNION`): ``J`` is then the geometric
    Jacobian in those axes, nonsingular wherever the arm is, and the pose has no singular or
    wrapping point (:mod:`elsync.plants.rotations`).
    ``friction = (Fv, Fs)``, diagonal; ``friction_smoothing = w > 0`` replaces ``sgn(q̇)`` by
    ``tanh(q̇ / w)``. ``payload`` adds a point mass at the tool frame's origin; ``armature`` the
    reflected rotor inertias ``Jm G²`` to the diagonal of ``Mq``.
    ``friction_symbols``: the coefficients are the symbols :attr:`friction_slot` (``[Fv; Fs]``,
    2n) instead of ``friction``'s numbers, and the arm is only evaluated symbolically: what a
    compiled loop builds, so that its arms with and without friction are one loop (the symbols
    become a parameter slot; a coefficient of 0 gives the numbers of an arm without the term).
    ``mass_symbols``: likewise every link's mass and inertia multiplied by the symbol
    :attr:`mass_slot` (after ``mass_scale``; not the payload nor the armature), so that its arms
    with and without a model error of that kind are one loop: a scale of 1 gives the numbers of
    the arm built with numbers to the last bit, another scale those of the arm built with that
    ``mass_scale`` up to rounding (of ``Mq``, and of the inertias, scaled after their rotation)."""

    def __init__(
        self, name: str, chain: Chain, *, outputs: Sequence[str] = OUTPUTS,
        orientation_offset: Sequence[float] = (0.0, 0.0, 0.0), orientation: str = "rpy",
        friction: tuple[Sequence[float], Sequence[float]] | None = None,
        friction_smoothing: float = 0.0, payload: float = 0.0, mass_scale: float = 1.0,
        armature: Sequence[float] | float = 0.0,
        damping: SingularityDamping = SingularityDamping(), envelope: Envelope | None = None, source: str = "",
        friction_symbols: bool = False, mass_symbols: bool = False,
    ) -> None:  # fmt: skip
        n = chain.n
        outputs = tuple(outputs)
        if len(outputs) != n or any(o not in OUTPUTS for o in outputs) or len(set(outputs)) != n:
            # pragma: no mutate block
            raise InputError(f"outputs must be {n} distinct names among {', '.join(OUTPUTS)} (one per joint), "
                             f"got {list(outputs)}")  # fmt: skip
        if orientation not in ORIENTATIONS:  # pragma: no mutate block
            raise InputError(f"orientation must be one of {', '.join(ORIENTATIONS)}, got {orientation!r}")
        if orientation == "quaternion" and outputs != OUTPUTS:  # pragma: no mutate block
            raise InputError(f"orientation = 'quaternion' needs all six outputs in this order ({', '.join(OUTPUTS)}), "
                             f"got {list(outputs)}")  # fmt: skip
        # (a string raised a TypeError, a NaN payload built an arm without one)
        if not (is_finite_real(payload) and payload >= 0):  # pragma: no mutate block
            raise InputError(f"payload must be a number ≥ 0 (kg, at the tool), got {payload!r}")
        if not (is_finite_real(mass_scale) and mass_scale > 0):  # pragma: no mutate block
            raise InputError(f"mass_scale must be a number > 0, got {mass_scale!r}")
        links = [Body(b.joint, b.mass * mass_scale, b.com, b.inertia * mass_scale) for b in chain.bodies]
        tool = [Body(n - 1, float(payload), chain.tool[:3, 3].copy(), np.zeros((3, 3)))] if payload > 0 else []

        def made(bodies: list[Body]) -> Chain:
            return Chain(chain.names, chain.origins, chain.axes, tuple(bodies), chain.tool, chain.gravity,
                         chain.efforts)  # fmt: skip

        numbers = made(links + tool)
        self.mass_slot = SX.sym(f"{name}_inertia_scale") if mass_symbols else None
        self.chain = numbers
        if self.mass_slot is not None:
            self.chain = made([replace(b, scale=self.mass_slot) for b in links] + tool)
        self.outputs, self.payload, self.dls, self.orientation = outputs, payload, damping, orientation
        Fv, Fs = friction if friction is not None else ((0.0,) * n, (0.0,) * n)
        try:
            self.Fv, self.Fs = (np.broadcast_to(np.asarray(f, float), (n,)).copy() for f in (Fv, Fs))
        except ValueError:
            raise InputError(f"friction must be (Fv, Fs), each a number or {n} numbers, got {friction!r}") from None
        if np.any(self.Fv < 0) or np.any(self.Fs < 0):  # pragma: no mutate block
            raise InputError("friction coefficients must be ≥ 0")
        self.friction_slot = SX.sym(f"{name}_friction", 2 * n) if friction_symbols else None
        if friction_symbols:
            self.Fv, self.Fs = self.friction_slot[:n], self.friction_slot[n:]
        self.friction_smoothing = float(friction_smoothing)
        self._R0 = rot_rpy(*orientation_offset)

        q, qd = SX.sym("q", n), SX.sym("qdot", n)
        try:
            self.armature = np.broadcast_to(np.asarray(armature, float), (n,)).copy()
        except ValueError:
            raise InputError(f"armature must be a number or {n} numbers, got {armature!r}") from None
        Mq, V = numbers.energies(q)
        armature = SX(np.diag(self.armature))
        Mq = ca.simplify(Mq + armature)
        if self.mass_slot is not None:
            # the numbers' matrix and the scale's share, (s − 1) Mq of the links: a scale of 1 gives
            # the arm's own Mq to the last bit (ca.simplify expands and collects: it folds the
            # numbers' products, which it could not do with symbols among them)
            V = self.chain.energies(q, inertia=False)[1]
            links_Mq = ca.simplify(made(links).energies(q)[0]) if tool else Mq - armature  # (this one: no 2nd Mq)
            Mq = Mq + (self.mass_slot - 1) * links_Mq
        free = {"allow_free": bool(self.slots)}  # (the functions hold the slots' symbols)
        funs = plant_functions(n, q, qd, Mq, christoffel_matrix(Mq, q, qd), _diagonal(self.Fv),
                          ca.gradient(V, q), SX.eye(n), free=bool(self.slots))  # fmt: skip
        units = {"x": "m", "y": "m", "z": "m", "roll": "rad", "pitch": "rad", "yaw": "rad"}
        quaternion = orientation == "quaternion"
        self.pose_signals = SignalInfo(
            dof_names=DOF_QUATERNION if quaternion else outputs, position_units=tuple(units[o] for o in outputs),
            velocity_units=tuple(units[o] + "/s" for o in outputs),
            force_units=tuple("N" if units[o] == "m" else "N m" for o in outputs),
            pose_names=POSE_QUATERNION if quaternion else (),
            pose_units=("m",) * 3 + ("1",) * 4 if quaternion else (),
        )  # fmt: skip
        joint_signals = SignalInfo(tuple(chain.names), ("rad",) * n, ("rad/s",) * n, ("N m",) * n)
        envelope = Envelope((-np.pi,) * n, (np.pi,) * n, (1.5,) * n) if envelope is None else envelope
        super().__init__(name, **funs, christoffel=True, signals=joint_signals, envelope=envelope, source=source)

        # Products by recursive Newton–Euler, without forming M or C: with b(u) = Cq(q, u) u (the
        # Coriolis vector, RNEA at zero acceleration and gravity), the Christoffel C is the
        # symmetric bilinear form that b is the square of, so C(q, q̇) y = ¼ [b(q̇ + y) − b(q̇ − y)]
        y = SX.sym("y", n)
        zero = SX.zeros(n)
        Cy = 0.25 * (self.chain.rnea(q, qd + y, zero, gravity=False) - self.chain.rnea(q, qd - y, zero, gravity=False))
        self._Cy = ca.Function("Cy", [q, qd, y], [Cy], free)
        self._Ma = ca.Function("Ma", [q, y], [self.chain.rnea(q, zero, y, gravity=False) + SX(self.armature) * y],
                               free)  # fmt: skip
        frames = self.chain.frames(q)
        R, p = frames[-1]
        # the geometric Jacobian at the tool, [v; ω] = [Jv; Jω] q̇ in base axes (Jω: the joints'
        # world axes), rows picked like the outputs: what a wrench [force; moment] works through
        Jw = ca.horzcat(*(frames[i][0] @ SX(self.chain.axes[i]) for i in range(n)))
        geometric = ca.vertcat(ca.jacobian(p, q), Jw)
        self._wrench_jac = ca.Function("geometric_jacobian", [q],
                                       [ca.vertcat(*(geometric[OUTPUTS.index(o), :] for o in outputs))])
        if quaternion:
            # the tool's quaternion as the product of the joints' along the chain: smooth in q
            # (Shepperd's branches only on the constant frames), relative to the offset
            Q = SX(rotations.of_matrix(np.eye(3)))
            for i in range(n):
                Q = rotations.mul(Q, rotations.mul(SX(rotations.of_matrix(self.chain.origins[i][:3, :3])),
                                                   rotations.about(self.chain.axes[i], q[i])))  # fmt: skip
            Q = rotations.mul(Q, SX(rotations.of_matrix(self.chain.tool[:3, :3])))
            f = ca.vertcat(p, rotations.mul(rotations.conj(SX(rotations.of_matrix(self._R0))), Q))
            J = ca.vertcat(ca.jacobian(p, q), SX(self._R0.T) @ Jw)  # [ṗ; ω in the offset's axes]
        else:
            full = ca.vertcat(p, rpy_of(SX(self._R0.T) @ R))
            f = ca.vertcat(*(full[OUTPUTS.index(o)] for o in outputs))
            J = ca.jacobian(f, q)
        self._pose = ca.Function("pose", [q], [f])
        self._jac = ca.Function("jacobian", [q], [J])
        self._jac_dot = ca.Function("jacobian_dot", [q, qd], [ca.jtimes(J, q, qd)])
        self._frames = ca.Function("frames", [q], [ca.horzcat(*(pp for _, pp in frames))])

    @property
    def slots(self) -> dict[str, SX]:
        """The symbols that stand for numbers a loop gives as parameters, by slot name:
        ``friction`` (``friction_symbols``) and ``inertia_scale`` (``mass_symbols``)."""
        named = {"friction": self.friction_slot, "inertia_scale": self.mass_slot}
        return {k: v for k, v in named.items() if v is not None}

    def _validate_inertia(self) -> None:
        if self.mass_slot is None:  # (symbolic masses: checked where the arm is built with numbers)
            super()._validate_inertia()

    @property
    def effort_limits(self) -> tuple[float, ...]:
        """The joints' torque limits [N m] from the URDF (``inf`` where it gives none)."""
        return self.chain.efforts or (np.inf,) * self.n

    # ---- joint space ------------------------------------------------------------------------
    def coriolis_times(self, x: Expr, xdot: Expr, y: Expr) -> Expr:
        return self._Cy(x, xdot, y)

    def inertia_times(self, x: Expr, a: Expr) -> Expr:
        return self._Ma(x, a)

    def static_friction(self, qdot: Expr) -> Expr:
        """``Fs sgn(q̇)`` (exact), or ``Fs tanh(q̇/w)`` with ``friction_smoothing = w > 0``."""
        if self.friction_slot is None and not np.any(self.Fs):
            return SX.zeros(self.n)
        w = self.friction_smoothing
        s = ca.tanh(qdot / w) if w > 0 else ca.sign(qdot)
        return SX(self.Fs) * s

    def friction(self, qdot: Expr) -> Expr:
        """``dq(q̇) = Fv q̇ + Fs sgn(q̇)``, eq. (55)."""
        return SX(self.Fv) * qdot + self.static_friction(qdot)

    def forward(self, x: Expr, v: Expr, tau_native: Expr, force: Expr | None = None, **_: Expr) -> tuple[Expr, Expr]:
        """``(q̇, q̈)`` under joint torques ``τq`` and a wrench ``force`` at the tool: its
        components named like the outputs, a force along x, y, z [N] and a moment about the base's
        x, y, z axes for roll, pitch, yaw [N m], applied as ``Jgᵀ w`` (:meth:`geometric_jacobian`)."""
        rhs = tau_native - self.coriolis_times(x, v, v) - self.friction(v) - self.g(x)
        if force is not None:
            rhs = rhs + self.geometric_jacobian(x).T @ force
        return v, self.inertia_solve(x, rhs)

    # ---- kinematics -------------------------------------------------------------------------
    def pose(self, q):
        """``x = f(q)``, eq. (53) (``[p; q]``, 7 numbers, with quaternion orientation)."""
        return self._call(self._pose, (q,), ("q",))

    def jacobian(self, q):
        """``J(q) = ∂f/∂q``, eq. (54); with quaternion orientation the geometric Jacobian
        ``[ṗ; ω] = J q̇`` (``ω`` about the offset frame's axes)."""
        return self._call(self._jac, (q,), ("q",))

    def geometric_jacobian(self, q):
        """``Jg(q)``: the tool's linear velocity (rows x, y, z) and angular velocity about the
        base's axes (rows roll, pitch, yaw), both in base axes, as ``Jg q̇``; rows as the outputs.
        It differs from :meth:`jacobian` in the orientation rows (roll–pitch–yaw rates are not an
        angular velocity)."""
        return self._call(self._wrench_jac, (q,), ("q",))

    def jacobian_dot(self, q, qdot):
        """``J̇(q, q̇)``."""
        return self._call(self._jac_dot, (q, qdot), ("q", "qdot"))

    def joint_positions(self, q) -> np.ndarray:  # pragma: no mutate block
        """Origins of the joint frames and of the tool (3 × (n+1)), for drawing the arm."""
        return np.asarray(self._frames(np.asarray(q, float)), dtype=float)

    def inverse_kinematics(self, x: Sequence[float], q_guess: Sequence[float], tol: float = 1e-10) -> np.ndarray:
        """``q`` with ``f(q) = x`` by damped Newton iterations from ``q_guess``."""
        # pragma: no mutate block
        q = np.asarray(q_guess, dtype=float).copy()
        target = np.asarray(x, dtype=float)
        for _ in range(200):
            err = np.asarray(self.operational.difference(target, self.pose(q)), dtype=float).reshape(-1)
            if np.linalg.norm(err) < tol:
                return q
            Jq = self.jacobian(q)
            q += Jq.T @ np.linalg.solve(Jq @ Jq.T + 1e-8 * np.eye(self.n), err)
        raise InputError(f"no joint configuration reaches the pose {target.round(4).tolist()} from "
                         f"{np.asarray(q_guess).round(3).tolist()} (outside the workspace?)")  # fmt: skip

    @cached_property
    def operational(self) -> OperationalSpace:
        """The arm as an Euler–Lagrange system in its operational coordinates."""
        return OperationalSpace(self)


def _diagonal(v) -> SX:
    """``diag(v)`` of numbers (their zeros folded away) or of symbols."""
    return SX(np.diag(v)) if isinstance(v, np.ndarray) else ca.diag(v)


def inverse(A: SX) -> SX:
    """``A⁻¹`` of a symbolic square matrix: CasADi's symbolic solve (its error grows like
    ``cond(A)²``: 2e-9 in ``X A − I`` at cond 9e3 on the Puma's Jacobian), then one Newton–Schulz
    step ``X + (I − X A) X``, which squares that residual: 1e-13, LAPACK's own at that state."""
    n = A.shape[0]
    X = ca.solve(A, SX.eye(n))
    return X + (SX.eye(n) - X @ A) @ X


class OperationalSpace(ELPlant):
    """An arm's dynamics in operational space, ``Mx ẍ + Cx ẋ + dx + gx = τx``.

    Its matrices depend on the joint configuration, not on the pose alone (the pose does not
    determine ``q``), so the *configuration argument of every method is ``q``*; the velocity
    argument is the operational ``ẋ``. Forces map as ``τq = Jᵀ τx``.

    **The model, in and out of the damped band.** One mobility defines it:
    ``Mx⁻¹ = J Mq⁻¹ Jᵀ + λ² I`` (``λ²`` from :class:`SingularityDamping`; its units are those of
    the mobility, 1/kg on position rows, 1/(kg m²) on orientation rows), and everything else
    follows from it with the dynamically consistent inverse ``J# = Mq⁻¹ Jᵀ Mx``:

    - ``Mx = (J Mq⁻¹ Jᵀ + λ² I)⁻¹``, symmetric positive definite and bounded by ``1/λ²`` at a
      singularity (P1 holds through it); the observer's ``Mx⁻¹`` is that mobility itself, the
      exact inverse of the ``Mx`` the control law uses;
    - ``q̇ = J# ẋ``, ``Dx = J#ᵀ Fv J#`` (symmetric, ≥ 0), ``gx = J#ᵀ gq``;
    - ``Cx = J#ᵀ Cq J# − Mx J̇ J# − ½ (dλ²/dt) Mx²``, with ``Cq``, ``J̇`` and ``dλ²/dt`` taken
      along one joint velocity ``q̇``: with ``Ṁq = Cq + Cqᵀ`` this makes ``Ṁx − 2 Cx`` skew
      (P2) for ``Ṁx`` along that same ``q̇``, whatever it is; the last term is what the
      ``∂λ²/∂q`` terms contribute. The loops evaluate the model at ``[q; q̇]`` with the arm's
      measured joint velocity, so P2 holds along the arm's real motion (inside the band
      ``J# J ≠ I``, so ``J# ẋ`` is not that motion: it is only the default where ``q̇`` is not
      given, as in :meth:`C`). P2 holds piecewise: ``λ²`` has a kink where ``det J`` changes sign.

    Outside the band (``λ² = 0``) this is the exact operational model ``Mx = J⁻ᵀ Mq J⁻¹``,
    ``Cx = J⁻ᵀ (Cq − Mq J⁻¹ J̇) J⁻¹`` (eqs. 53–54), computed with ``J⁻¹`` by a direct solve of
    ``J`` (not the normal equations, which square its condition number). ``λ²`` and its slope
    vanish at the band's edge, so the two agree there to first order.

    Inside the band the model is no longer the arm's: the control law and the observer see a
    model error ``δ = τx − (Mx ẍ + Cx ẋ + Dx ẋ + gx)`` on the arm's motion, which vanishes at the
    band's edge and which the schemes' proofs treat like any other model error (on
    robot/planar-singular it stays within 0.2 % of the force, tests/test_robot.py); in exchange
    the matrices the proofs need (P1, P2, ``Mx Mx⁻¹ = I``) hold everywhere. Note that ``λ²`` is
    one number added to rows in 1/kg (position) and 1/(kg m²) (orientation), and that on a 6-DOF
    arm ``|det J|`` itself mixes metres and radians: the schedule's numbers are per arm."""

    def __init__(self, arm: Arm) -> None:
        self.arm = arm
        n = arm.n
        q, xd, y = SX.sym("q", n), SX.sym("xdot", n), SX.sym("y", n)
        J = arm.jacobian(q)
        lam2 = arm.dls.lam2(ca.fabs(ca.det(J)))
        Jinv = inverse(J)  # exact branch: a direct solve
        if arm.dls.threshold > 0:
            damped = lam2 > 0
            B = ca.solve(arm.M(q), J.T)  # Mq⁻¹ Jᵀ
            Mx_d = inverse(J @ B + lam2 * SX.eye(n))
            Jsharp = ca.if_else(damped, B @ Mx_d, Jinv)
            Mx = ca.if_else(damped, Mx_d, Jinv.T @ arm.M(q) @ Jinv)

            def mx_times(v: SX) -> SX:
                return ca.if_else(damped, Mx_d @ v, Jinv.T @ arm.inertia_times(q, Jinv @ v))
        else:  # no damping configured: the exact model alone
            Jsharp, Mx = Jinv, Jinv.T @ arm.M(q) @ Jinv

            def mx_times(v: SX) -> SX:
                return Jinv.T @ arm.inertia_times(q, Jinv @ v)

        qd = SX.sym("qdot", n)  # the joint velocity Cx is taken along (see the class docstring)
        lam2_dot = ca.jtimes(lam2, q, qd)
        Jdot = arm.jacobian_dot(q, qd)
        Cq = Jsharp.T @ arm.C(q, qd) @ Jsharp - Mx @ Jdot @ Jsharp - 0.5 * lam2_dot * (Mx @ Mx)
        Cx = ca.substitute(Cq, qd, Jsharp @ xd)  # the matrix C(q, ẋ): along the model's own q̇ = J# ẋ
        free = {"allow_free": bool(arm.slots)}  # (the arm's slots' symbols)
        funs = plant_functions(n, q, xd, Mx, Cx, Jsharp.T @ _diagonal(arm.Fv) @ Jsharp, Jsharp.T @ arm.g(q), J,
                               free=bool(arm.slots))  # fmt: skip
        super().__init__(f"{arm.name}-operational", **funs, christoffel=False, signals=arm.pose_signals,
                         envelope=arm.envelope, source=arm.source)  # fmt: skip
        z = Jsharp @ y
        c_y = Jsharp.T @ arm.coriolis_times(q, qd, z) - mx_times(Jdot @ z) - 0.5 * lam2_dot * mx_times(mx_times(y))
        self._products = {
            "inertia_times": ca.Function("Mx_a", [q, y], [mx_times(y)], free),
            "coriolis_times": ca.Function("Cx_y", [q, xd, y], [ca.substitute(c_y, qd, Jsharp @ xd)], free),
            "coriolis_times_joint": ca.Function("Cx_y_q", [q, qd, y], [c_y], free),
            "damping_times": ca.Function("Dx_y", [q, xd, y], [Jsharp.T @ (SX(arm.Fv) * z)], free),
            "inertia_solve": ca.Function("Mx_inv_b", [q, y], [J @ arm.inertia_solve(q, J.T @ y) + lam2 * y], free),
        }  # fmt: skip
        self._coriolis_joint = ca.Function("Cx_q", [q, qd], [Cq], free)
        if arm.orientation == "quaternion":  # the pose [p; q] (rotations: the orientation error)
            a, b, e = SX.sym("a", 7), SX.sym("b", 7), SX.sym("e", 6)
            self._pose_ops = {
                "difference": ca.Function("pose_difference", [a, b],
                                          [ca.vertcat(a[:3] - b[:3], rotations.error(a[3:], b[3:]))]),
                "subtract": ca.Function("pose_subtract", [a, e],
                                        [ca.vertcat(a[:3] - e[:3], rotations.subtract(a[3:], e[3:]))]),
                "pose_rate": ca.Function("pose_rate", [a, e], [ca.vertcat(e[:3], rotations.rate(a[3:], e[3:]))]),
            }  # fmt: skip
        self._lam2 = ca.Function("lam2", [q], [lam2])
        self._jsharp = ca.Function("Jsharp", [q], [Jsharp], free)  # (Mq's in the damped band)
        self._qdot = ca.Function("qdot", [q, xd], [Jsharp @ xd], free)

    @property
    def pose_size(self) -> int:
        return 7 if self.arm.orientation == "quaternion" else self.n

    def _pose_op(self, name: str, x: Expr, y: Expr) -> Expr:
        if self.arm.orientation != "quaternion":
            return getattr(super(), name)(x, y)
        if _is_symbolic(x) or _is_symbolic(y):
            return self._pose_ops[name](x, y)
        return np.asarray(self._pose_ops[name](np.asarray(x, float), np.asarray(y, float)), dtype=float).reshape(-1)

    def difference(self, a: Expr, b: Expr) -> Expr:
        """``[pa − pb; e]``, ``e`` the orientation error (:func:`rotations.error`) with quaternion
        orientation; ``a − b`` with roll–pitch–yaw."""
        return self._pose_op("difference", a, b)

    def subtract(self, a: Expr, e: Expr) -> Expr:
        return self._pose_op("subtract", a, e)

    def pose_rate(self, x: Expr, xdot: Expr) -> Expr:
        """``[ṗ; ½ ω ⊗ q + κ (1 − |q|²) q]`` with quaternion orientation (:func:`rotations.rate`)."""
        return self._pose_op("pose_rate", x, xdot)

    def _split(self, at: Expr) -> tuple[Expr, Expr | None]:
        """``at`` is ``q``, or ``[q; q̇]`` with the measured joint velocity (what the loops pass)."""
        if at.shape[0] == 2 * self.n:
            return at[: self.n], at[self.n :]
        return at, None

    def coriolis_matrix(self, q, qdot) -> np.ndarray:
        """``Cx`` taken along the joint velocity ``qdot`` (numbers in, numpy out)."""
        return np.asarray(self._coriolis_joint(np.asarray(q, float), np.asarray(qdot, float)), dtype=float)

    def _validate_inertia(self) -> None:
        pass  # Mx is unbounded at kinematic singularities by nature; the arm's Mq was checked

    def inertia_times(self, x: Expr, a: Expr) -> Expr:
        return self._products["inertia_times"](self._split(x)[0], a)

    def coriolis_times(self, x: Expr, xdot: Expr, y: Expr) -> Expr:
        """``Cx y``, along the measured joint velocity where ``x = [q; q̇]``, else along
        ``q̇ = J# ẋ``."""
        q, qd = self._split(x)
        if qd is None:
            return self._products["coriolis_times"](q, xdot, y)
        return self._products["coriolis_times_joint"](q, qd, y)

    def damping_times(self, x: Expr, xdot: Expr, y: Expr) -> Expr:
        return self._products["damping_times"](self._split(x)[0], xdot, y)

    def inertia_solve(self, x: Expr, b: Expr) -> Expr:
        return self._products["inertia_solve"](self._split(x)[0], b)

    def M(self, x):  # noqa: N802
        return super().M(self._split(x)[0]) if _is_symbolic(x) else super().M(x)

    def C(self, x, xdot):  # noqa: N802
        if _is_symbolic(x) and (qd := self._split(x)[1]) is not None:
            return self._coriolis_joint(self._split(x)[0], qd)
        return super().C(x, xdot)

    def D(self, x, xdot):  # noqa: N802
        return super().D(self._split(x)[0], xdot) if _is_symbolic(x) else super().D(x, xdot)

    def g(self, x):
        return super().g(self._split(x)[0]) if _is_symbolic(x) else super().g(x)

    def damping_level(self, q: Expr) -> Expr:
        """The model's damping ``λ²`` at ``q`` (0: the exact model)."""
        return self._lam2(self._split(q)[0])

    def velocity(self, x: Expr, v: Expr) -> Expr:
        """``ẋ = J(q) q̇``."""
        return self.arm.jacobian(self._split(x)[0]) @ v

    def native_velocity(self, x: Expr, xdot: Expr) -> Expr:
        return self._qdot(self._split(x)[0], xdot)

    def native_force(self, x: Expr, tau_generalized: Expr) -> Expr:
        """``τq = Jᵀ τx``."""
        return self.arm.jacobian(self._split(x)[0]).T @ tau_generalized

    def generalized_force(self, x: Expr, tau_native: Expr) -> Expr:
        """``τx = J#ᵀ τq`` (``J⁻ᵀ τq`` away from singularities)."""
        return self._jsharp(self._split(x)[0]).T @ tau_native

    def forward(self, *args, **kwargs):  # the simulation runs the joint-space plant
        return self.arm.forward(*args, **kwargs)


# ---- the shipped models ---------------------------------------------------------------------
def from_urdf(path: str | Path, base: str | None = None, tip: str | None = None, *, name: str | None = None,
              gravity: Sequence[float] = GRAVITY, **options) -> Arm:  # fmt: skip
    """A serial revolute arm from a URDF file, from link ``base`` to link ``tip`` (defaults:
    the root and the only leaf). ``options`` are :class:`Arm`'s (outputs, friction, payload, …)."""
    chain = chain_from_urdf(path, base, tip, gravity)
    return Arm(name or Path(path).stem, chain, source=f"URDF {Path(path).name}", **options)


def puma560(**options) -> Arm:
    """The Puma 560 (6 DOF; Corke and Armstrong-Hélouvry 1994) with its motors' armature,
    operational coordinates ``x, y, z, roll, pitch, yaw`` of the wrist flange, orientation
    relative to the tool pointing down (roll π). Published joint friction with ``friction=True``."""
    if options.get("friction") is True:
        options["friction"] = PUMA560_FRICTION
    options.setdefault("orientation_offset", (np.pi, 0.0, 0.0))
    options.setdefault("armature", PUMA560_ARMATURE)
    return from_urdf(model_file("puma560.urdf"), "base_link", "tool", name="puma560", **options)


@dataclass(frozen=True)
class Planar2Params:
    """A two-link arm in the vertical x–z plane (joint axes along −y, angles from the x axis,
    gravity along −z): link lengths ``l``, masses ``m``, centres of mass ``lc`` along the links,
    inertias ``I`` about them (uniform rods), peak joint torques ``tau_max`` (chosen: 2.4 and
    4 times the largest static gravity torques of the bare arm, 12.3 and 2.45 N m, leaving room
    to accelerate it and a 0.5 kg payload, like a small direct-drive arm's)."""

    l1: float = 0.5
    l2: float = 0.5
    m1: float = 2.0
    m2: float = 1.0
    lc1: float = 0.25
    lc2: float = 0.25
    I1: float = 2.0 * 0.5**2 / 12
    I2: float = 1.0 * 0.5**2 / 12
    g: float = 9.81
    tau_max: tuple[float, float] = (30.0, 10.0)


PLANAR2_SOURCE = ("Planar two-link arm of uniform rods (elsync.plants.arm.Planar2Params); effort: chosen, 2.4 and 4 "
                  "times the bare arm's largest static gravity torques. Generated by elsync.plants.arm.planar2_urdf().")


def planar2_expressions(p: Planar2Params, q: SX, payload: float = 0.0) -> tuple[SX, SX]:
    """The textbook closed form of the planar arm: ``(M(q), V(q))`` (payload a point mass at the tip)."""
    c2 = ca.cos(q[1])
    m2, lc2, I2 = p.m2 + payload, (p.m2 * p.lc2 + payload * p.l2) / (p.m2 + payload), p.I2
    I2 = I2 + p.m2 * (p.lc2 - lc2) ** 2 + payload * (p.l2 - lc2) ** 2  # about the combined centre
    a = p.I1 + p.m1 * p.lc1**2 + I2 + m2 * (p.l1**2 + lc2**2)
    b = m2 * p.l1 * lc2
    d = I2 + m2 * lc2**2
    M = ca.vertcat(ca.horzcat(a + 2 * b * c2, d + b * c2), ca.horzcat(d + b * c2, d))
    V = p.g * ((p.m1 * p.lc1 + m2 * p.l1) * ca.sin(q[0]) + m2 * lc2 * ca.sin(q[0] + q[1]))
    return M, V


def planar2(**options) -> Arm:
    """The planar two-link arm (shipped as ``planar2.urdf``, equal to :func:`planar2_expressions`;
    a test checks both against Pinocchio), operational coordinates the tip's ``x, z``."""
    options.setdefault("outputs", ("x", "z"))
    return from_urdf(model_file("planar2.urdf"), "base_link", "tool", name="planar2", **options)


def planar2_urdf(p: Planar2Params = Planar2Params()) -> str:  # pragma: no mutate block
    """The URDF of :class:`Planar2Params` (the shipped ``planar2.urdf``)."""
    def link(name: str, m: float, lc: float, I: float) -> str:  # noqa: E741
        return (f'  <link name="{name}">\n    <inertial>\n      <origin xyz="{lc!r} 0 0" rpy="0 0 0"/>\n'
                f'      <mass value="{m!r}"/>\n'
                f'      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="{I!r}" iyz="0" izz="{I!r}"/>\n'
                "    </inertial>\n  </link>")  # fmt: skip

    def joint(name: str, parent: str, child: str, x: float, effort: float) -> str:
        return (f'  <joint name="{name}" type="revolute">\n    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
                f'    <origin xyz="{x!r} 0 0" rpy="0 0 0"/>\n    <axis xyz="0 -1 0"/>\n'
                f'    <limit lower="-3.1416" upper="3.1416" effort="{effort!r}" velocity="10"/>\n'
                "  </joint>")  # fmt: skip

    return "\n".join([
        '<?xml version="1.0"?>', '<robot name="planar2">', f"  <!-- {PLANAR2_SOURCE} -->",
        '  <link name="base_link"/>',
        joint("joint1", "base_link", "link1", 0.0, p.tau_max[0]), link("link1", p.m1, p.lc1, p.I1),
        joint("joint2", "link1", "link2", p.l1, p.tau_max[1]), link("link2", p.m2, p.lc2, p.I2),
        f'  <joint name="tool_joint" type="fixed">\n    <parent link="link2"/>\n    <child link="tool"/>\n'
        f'    <origin xyz="{p.l2!r} 0 0" rpy="0 0 0"/>\n  </joint>', '  <link name="tool"/>', "</robot>", "",
    ])  # fmt: skip
