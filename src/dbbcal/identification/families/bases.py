"""Per-sample joint-offset bases of the parameter families: plain functions of the joints.

Every family beyond geometry is a joint offset linear in its parameters,
``dq = B(q, context) @ x`` with ``B`` (N, n, k): rad of joint offset per unit of each
parameter (mm per unit on a prismatic joint), added to the joints before the forward
kinematics. These functions compute ``B`` from the joints ``q`` (N, n) rad and the
:class:`~dbbcal.identification.context.SampleContext` of the samples; they are what the
observation model's extensions bind (:mod:`dbbcal.identification.families.extension`),
what a calibrated model evaluates at new joints
(:class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot`), and what the ball-bar
diagnostics rank against a residual. Parameter units are the ones the model file shows:

* :func:`compliance_basis`: ``x`` = joint compliance times a lumped mass, urad/(N m) x kg
  (``c_j m_i``), and the joint compliance itself, urad/(N m), for a payload of known
  mass; ``dq_j = c_j tau_j`` with ``tau_j`` the gravity torque about joint j's axis
  (N m, positive turning the joint positively) of a point mass at a point of the chain.
* :func:`transmission_basis`: ``x`` = the cosine and sine amplitudes of harmonic h of
  joint j's own angle, urad: ``dq_j = a cos(h q_j) + b sin(h q_j)``.
* :func:`lost_motion_basis`: ``x`` = the lost motion (the full width b of the hysteresis),
  urad: ``dq_j = -(b / 2) s_j`` with the flank state ``s_j`` in [-1, 1] (below), that of
  the motion, or on a gravity-loaded joint that of its torque, or that of the net torque
  through the gear (:func:`net_flank_state`: the load's flank where the gravity torque
  beats a friction level, the motion's where it does not). Its derivative in the width
  when the transition is the width itself (the play operator),
  :func:`lost_motion_width_derivative`, is what the ball-bar diagnostics fit widths with.
* :func:`servo_basis`: ``x`` = the following lag of joint j minus that of a reference
  joint, ms: ``dq_j = -lag_j qdot_j`` (the drive trails its command by ``lag qdot``).

Gravity is ``-g`` along the z axis of the frame the robot model is expressed in (its
world: base frame of the first joint's ``[base]`` transform); a robot mounted on a wall or
ceiling needs its ``[base]`` to say so.
"""

from __future__ import annotations

import numpy as np

from dbbcal.errors import InputError
from dbbcal.kinematics.fk import as_joint_array, fk_frames_t

__all__ = ["G_STANDARD", "TOOL_POINT", "compliance_basis", "flank_state", "gravity_levers",
           "lost_motion_basis", "lost_motion_width_derivative", "net_flank_state",
           "play_columns", "servo_basis", "transmission_basis"]

G_STANDARD = 9.80665
"""Standard gravity, m/s^2."""

TOOL_POINT = -1
"""Mass point index meaning the tool point (the tool frame's origin)."""

URAD = 1e-6
MS = 1e-3


def _joint_array(q) -> np.ndarray:
    q = np.asarray(q)
    if q.ndim != 2:
        raise InputError(f"the joints must be an (N, n) array; got shape {q.shape}.")
    return q


def gravity_levers(robot, q: np.ndarray, points, params=None) -> np.ndarray:
    """(N, n, len(points)) gravity torque about each joint axis per kg at each mass point,
    N m/kg: ``g z_j . ((P_i - o_j) x (-e_z))`` (lengths converted to m), zero for a point
    the joint does not move and for a prismatic joint (compliance of a slide is not
    modelled).

    ``points`` are frame indices k (2 <= k <= n: the origin of joint k's frame, on its
    axis, which joints 1 .. k-1 move) or :data:`TOOL_POINT` (the tool frame's origin,
    moved by every joint). ``params`` optionally overrides the robot's parameters.
    """
    qa = as_joint_array(robot, q)[0]
    frames, tool = fk_frames_t(robot, qa, params)         # (n + 1, 3, 4, N), (3, 4, N)
    n = robot.n_joints
    out = np.zeros((qa.shape[0], n, len(points)))
    for i, k in enumerate(points):
        if k == TOOL_POINT:
            p, beyond = tool[:, 3], n
        else:
            if not 2 <= int(k) <= n:
                raise InputError(f"mass point {k}: a frame index 2..{n} or the tool point.")
            p, beyond = frames[int(k), :, 3], int(k) - 1
        for j in range(beyond):                           # joints 1 .. beyond move it
            if robot.prismatic[j]:
                continue
            z, o = frames[j + 1, :, 2], frames[j + 1, :, 3]
            d = p - o
            out[:, j, i] = G_STANDARD * 1e-3 * (z[1] * d[0] - z[0] * d[1])
    return out


def compliance_basis(q, context=None, *, robot, pairs, payload_joints=(),
                     params=None) -> np.ndarray:
    """(N, n, len(pairs) + len(payload_joints)) the gravity-compliance basis.

    ``pairs`` are ``(joint, point)``: joint 1-based, point as in :func:`gravity_levers`;
    column ``(j, i)`` is joint j's deflection per urad/(N m) x kg of ``c_j m_i``. Then one
    column per joint of ``payload_joints`` (1-based): the deflection per urad/(N m) of
    ``c_j`` under the context's ``payload_kg`` at the tool point (zero where the payload
    is unknown or none).
    """
    q = _joint_array(q)
    pts = sorted({int(p) for _, p in pairs} | ({TOOL_POINT} if payload_joints else set()))
    lev = gravity_levers(robot, q, pts, params)
    n_pose, n = q.shape
    basis = np.zeros((n_pose, n, len(pairs) + len(payload_joints)))
    for c, (j, p) in enumerate(pairs):
        basis[:, int(j) - 1, c] = URAD * lev[:, int(j) - 1, pts.index(int(p))]
    if payload_joints:
        pay = np.zeros(n_pose) if context is None or context.payload_kg is None \
            else context.payload_kg
        tool = lev[:, :, pts.index(TOOL_POINT)]
        for c, j in enumerate(payload_joints, start=len(pairs)):
            basis[:, int(j) - 1, c] = URAD * pay * tool[:, int(j) - 1]
    return basis


def transmission_basis(q, context=None, *, terms) -> np.ndarray:
    """(N, n, 2 len(terms)) the transmission-error basis: for every ``(joint, order)`` of
    ``terms`` (joint 1-based, order h > 0: per output turn; a gear's own order is its
    ratio) the columns ``cos(h q_j)`` and ``sin(h q_j)``, rad per urad."""
    q = _joint_array(q)
    basis = np.zeros((*q.shape, 2 * len(terms)), dtype=q.dtype)
    for c, (j, h) in enumerate(terms):
        a = float(h) * q[:, int(j) - 1]
        basis[:, int(j) - 1, 2 * c] = URAD * np.cos(a)
        basis[:, int(j) - 1, 2 * c + 1] = URAD * np.sin(a)
    return basis


def flank_state(context, joint: int, transition_rad: float, torque=None) -> np.ndarray:
    """(N,) the flank state ``s`` in [-1, 1] of joint ``joint`` (1-based).

    With ``torque`` (N,) (a gravity-loaded joint) the teeth bear on the flank the load
    presses them on, whatever the motion: ``s = sign(torque)``. Otherwise the flank
    follows the motion: ``s`` is the context's approach sign, reached linearly over the
    first ``transition_rad`` of travel after a reversal (from the other flank at the
    reversal: the play operator of width ``transition_rad`` when ``transition_rad`` is the
    lost motion itself), 0 where the approach is unknown.
    """
    if torque is not None:
        return np.sign(np.asarray(torque, float))
    if context is None:
        raise InputError("the lost-motion family needs the samples' approach directions "
                         "(a SampleContext).")
    a = context.approach[:, joint - 1]
    t = context.travel_rad[:, joint - 1]
    if transition_rad <= 0:
        return a.copy()
    ramp = np.minimum(1.0, t / float(transition_rad))
    return a * (2.0 * ramp - 1.0)


def net_flank_state(context, joint: int, transition_rad: float, torque,
                    friction: float) -> np.ndarray:
    """(N,) the flank state ``s`` in [-1, 1] of joint ``joint`` (1-based) under the net
    torque through its gear.

    The model (backlash with Coulomb friction, quasi-static): to move the joint the drive
    transmits ``T = T_f a - T_g``, the friction ``T_f`` (>= 0) against the direction of
    motion ``a`` (+1/-1) and the gravity torque ``T_g`` (``torque`` (N,), positive
    turning the joint positively: it pushes the output ahead of its input); the teeth
    bear on the flank of the sign of ``T``, and at rest the output stays on the flank it
    stopped on (static friction holds it up to ``T_f``). So ``s = sign(T_f a - T_g)``:

    * where ``|T_g| < friction`` the friction's, i.e. the motion's, flank: the state of
      :func:`flank_state` (its linear transition after a reversal, 0 where the approach
      is unknown);
    * elsewhere the load's: ``-sign(T_g)``, whatever the motion (a reversal moves nothing).

    ``friction`` is the level ``T_f`` in the units of ``torque`` (a torque estimate known
    up to a scale: the same scale); ``inf`` gives the motion's flank everywhere, 0 the
    load's (the opposite sign of the flank ``sign(T_g)`` of :func:`flank_state` with a
    torque). Assumed: a friction level constant over the joint's range and speed (no
    Stribeck or load dependence), the inertia torques of the slow motion neglected, and
    the change of flank at ``|T_g| = T_f`` a step (a real gear spreads it over a torque
    band of a few per cent of the rated torque).
    """
    if not (friction >= 0):
        raise InputError(f"the friction level of joint {joint} must be >= 0; got "
                         f"{friction!r}.")
    t = np.asarray(torque, float)
    motion = flank_state(context, joint, transition_rad)
    return np.where(np.abs(t) < friction, motion, -np.sign(t))


def lost_motion_basis(q, context=None, *, joints, transition_rad: float,
                      torque_joints=(), torques=None, net_joints=(),
                      friction=None) -> np.ndarray:
    """(N, n, len(joints) + len(torque_joints) + len(net_joints)) the lost-motion basis:
    column j is ``-s_j / 2`` rad per urad of the width b (:func:`flank_state`): first the
    joints whose flank follows the motion, then those (``torque_joints``, 1-based) whose
    flank follows the sign of ``torques[j]`` ((N,) torque estimate of a gravity-loaded
    joint), then those (``net_joints``) whose flank follows the net torque
    (:func:`net_flank_state` of ``torques[j]`` at the level ``friction[j]``)."""
    q = _joint_array(q)
    torques = torques or {}
    friction = friction or {}
    basis = np.zeros((*q.shape, len(joints) + len(torque_joints) + len(net_joints)))
    for c, j in enumerate(joints):
        s = flank_state(context, int(j), transition_rad)
        basis[:, int(j) - 1, c] = -0.5 * URAD * s
    for c, j in enumerate(torque_joints, start=len(joints)):
        s = flank_state(context, int(j), transition_rad, torques[int(j)])
        basis[:, int(j) - 1, c] = -0.5 * URAD * s
    for c, j in enumerate(net_joints, start=len(joints) + len(torque_joints)):
        s = net_flank_state(context, int(j), transition_rad, torques[int(j)],
                            float(friction[int(j)]))
        basis[:, int(j) - 1, c] = -0.5 * URAD * s
    return basis


def lost_motion_width_derivative(q, context, *, joints, width_rad: float) -> np.ndarray:
    """(N, n, len(joints)) the derivative, rad per urad, of the lost-motion offset of a
    flank that follows the motion with the transition equal to the lost motion itself,
    ``dq_j = -(b / 2) s_j(b)`` (:func:`lost_motion_basis` with ``transition_rad = b``
    times b: the play operator of width b), with respect to b at ``b = width_rad``.

    ``d(b s_j(b)) / db`` is the approach sign where the joint has travelled at least b
    since its last reversal, and minus it within the transition (the output still on the
    other flank, the offset changing one for one with the input's travel), so column j is
    ``-(1/2)`` times that: a Gauss-Newton basis for a fit of the width (at ``width_rad``
    0 it is :func:`lost_motion_basis`'s ``-s_j / 2``). 0 where the approach is unknown.
    """
    q = _joint_array(q)
    if context is None:
        raise InputError("the lost-motion family needs the samples' approach directions "
                         "(a SampleContext).")
    out = np.zeros((*q.shape, len(joints)))
    for c, j in enumerate(joints):
        out[:, int(j) - 1, c] = -0.5 * URAD * _play_slope_sign(context, int(j), width_rad)
    return out


def _play_slope_sign(context, joint: int, width_rad: float) -> np.ndarray:
    """(N,) ``d(b s_j(b)) / db`` at ``b = width_rad``: the approach sign where joint
    ``joint`` (1-based) has travelled at least b since its last reversal, minus it within
    the transition."""
    a = context.approach[:, joint - 1]
    settled = context.travel_rad[:, joint - 1] >= float(width_rad)
    return np.where(settled, a, -a)


def play_columns(context, joint: int, width_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """((N,), (N,)) joint ``joint``'s (1-based) column of :func:`lost_motion_basis` with
    ``transition_rad = width_rad`` and of :func:`lost_motion_width_derivative` at
    ``width_rad``, rad per urad: the same values, without the (N, n, 1) arrays (the
    ball-bar diagnostics evaluate them per joint and width)."""
    if context is None:
        raise InputError("the lost-motion family needs the samples' approach directions "
                         "(a SampleContext).")
    return (-0.5 * URAD * flank_state(context, joint, width_rad),
            -0.5 * URAD * _play_slope_sign(context, joint, width_rad))


def servo_basis(q, context=None, *, joints) -> np.ndarray:
    """(N, n, len(joints)) the servo following-error basis: column j is ``-qdot_j`` rad
    per ms of lag (joint j's lag less the reference joint's, which is held: a lag common
    to every joint moves a circle along itself, which the bar does not see and import
    ballbar's clock offset absorbs). Zero where the velocity is unknown (static data)."""
    q = _joint_array(q)
    basis = np.zeros((*q.shape, len(joints)))
    if context is None or context.qdot is None:
        return basis
    for c, j in enumerate(joints):
        basis[:, int(j) - 1, c] = -MS * context.qdot[:, int(j) - 1]
    return basis
