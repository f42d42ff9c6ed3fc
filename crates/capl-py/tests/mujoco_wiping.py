"""Wiping demonstrations recorded in MuJoCo, a simulator independent of capl.

The arm is built from a shipped URDF's joints (a mass at every joint, gravity compensated),
driven through position servos; the tool is a compliant pad on a tilted table. A scripted
demonstrator, using MuJoCo's own kinematics and contact forces, presses the pad onto the
table, keeps it aligned with the table, wipes circles and optionally turns the tool about its
axis. The recording is what a robot logs: joint positions and measured joint velocities.
"""

import math
import xml.etree.ElementTree as ET

import numpy as np

import mujoco


def _quat_from_rpy(rpy):
    r, p, y = rpy
    cr, sr = math.cos(r / 2), math.sin(r / 2)
    cp, sp = math.cos(p / 2), math.sin(p / 2)
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def _floats(text, default):
    return [float(v) for v in text.split()] if text else list(default)


def arm_mjcf(urdf_path, base, tip, table_normal, table_point, damping_ratio=1.0, time_const=0.03):
    """MJCF of the URDF chain `base -> tip` on a table through `table_point` with unit normal
    `table_normal` (towards the arm). The pad's contact is soft: `time_const` and
    `damping_ratio` are MuJoCo's `solref` (contact stiffness and damping)."""
    root = ET.parse(urdf_path).getroot()
    joints = {j.find("child").get("link"): j for j in root.findall("joint")}
    chain = []
    link = tip
    while link != base:
        j = joints[link]
        chain.append(j)
        link = j.find("parent").get("link")
    chain.reverse()
    body_xml = ""
    closing = ""
    for j in chain:
        o = j.find("origin")
        xyz = _floats(o.get("xyz") if o is not None else None, (0, 0, 0))
        rpy = _floats(o.get("rpy") if o is not None else None, (0, 0, 0))
        quat = _quat_from_rpy(rpy)
        name = j.find("child").get("link")
        body_xml += (
            f'<body name="{name}" pos="{xyz[0]} {xyz[1]} {xyz[2]}" '
            f'quat="{quat[0]} {quat[1]} {quat[2]} {quat[3]}" gravcomp="1">'
        )
        length = math.sqrt(sum(v * v for v in xyz))
        if j.get("type") in ("revolute", "continuous", "prismatic"):
            axis = _floats(j.find("axis").get("xyz"), (0, 0, 1))
            kind = "hinge" if j.get("type") != "prismatic" else "slide"
            lim = j.find("limit")
            rng = ""
            if lim is not None and j.get("type") != "continuous":
                rng = f'range="{lim.get("lower")} {lim.get("upper")}" limited="true"'
            body_xml += (
                f'<joint name="{j.get("name")}" type="{kind}" axis="{axis[0]} {axis[1]} {axis[2]}" '
                f'{rng} damping="0.5" armature="0.1"/>'
            )
            # A sphere at the joint carries the link's mass.
            body_xml += (
                f'<geom type="sphere" size="0.04" mass="{max(0.5, 3.0 * length):.3f}" '
                'contype="0" conaffinity="0"/>'
            )
        closing = "</body>" + closing
    pad = (
        '<geom name="pad" type="cylinder" size="0.025 0.006" pos="0 0 -0.006" mass="0.2" '
        f'friction="0.3 0.005 0.0001" solref="{time_const} {damping_ratio}" '
        'solimp="0.9 0.99 0.004" contype="1" conaffinity="1"/>'
        '<site name="tool" pos="0 0 0" size="0.005"/>'
    )
    arm = body_xml + pad + closing
    n = np.asarray(table_normal, float)
    n /= np.linalg.norm(n)
    # The table: a thick box whose top face holds table_point, its z axis along n.
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s = np.linalg.norm(axis)
    angle = math.atan2(s, float(z @ n))
    q = (1.0, 0.0, 0.0, 0.0) if s < 1e-12 else (math.cos(angle / 2), *(math.sin(angle / 2) * axis / s))
    centre = np.asarray(table_point, float) - 0.05 * n
    actuators = "".join(
        f'<position joint="{j.get("name")}" kp="2000" kv="200" ctrlrange="-3.2 3.2"/>'
        for j in chain
        if j.get("type") in ("revolute", "continuous", "prismatic")
    )
    return f"""<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="table" type="box" size="0.4 0.4 0.05" pos="{centre[0]} {centre[1]} {centre[2]}"
          quat="{q[0]} {q[1]} {q[2]} {q[3]}" friction="0.3 0.005 0.0001" contype="1" conaffinity="1"/>
    <body name="{base}">{arm}</body>
  </worldbody>
  <actuator>{actuators}</actuator>
  <sensor><force site="tool"/></sensor>
</mujoco>"""


def _tool_frame(model, data, site):
    return data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()


def record_wiping(
    urdf_path,
    base,
    tip,
    q0,
    tilt_rpy,
    seconds=12.0,
    rate_hz=100.0,
    turn_deg=0.0,
    turn_period=3.0,
    force=10.0,
    damping_ratio=1.0,
    radius=0.04,
    circle_period=4.0,
    seed=0,
):
    """A wiping demonstration: `(q, u, n, f)` with `q`, `u` `(T, n)` at `rate_hz`, the table's
    unit normal `n` (towards the arm) and the pad's normal force `f` `(T,)` (N). The table is tilted by `tilt_rpy` (roll, pitch) about
    the tool point at `q0` (the tool there points into the table)."""
    rng = np.random.default_rng(seed)
    # Where the tool is at q0, from a model without a table.
    probe = mujoco.MjModel.from_xml_string(arm_mjcf(urdf_path, base, tip, [0, 0, 1], [0, 0, -5]))
    pd = mujoco.MjData(probe)
    pd.qpos[:] = q0
    mujoco.mj_forward(probe, pd)
    site = mujoco.mj_name2id(probe, mujoco.mjtObj.mjOBJ_SITE, "tool")
    p0, r0 = _tool_frame(probe, pd, site)
    roll, pitch = tilt_rpy
    rx = np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]])
    ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
    n = ry @ rx @ (-r0[:, 2])  # the tool's z points into the table: n is against it
    n /= np.linalg.norm(n)
    point = p0 - 0.004 * n  # 4 mm below the tool point: an approach, then contact
    model = mujoco.MjModel.from_xml_string(
        arm_mjcf(urdf_path, base, tip, n, point, damping_ratio=damping_ratio)
    )
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    data.ctrl[:] = q0
    mujoco.mj_forward(model, data)
    dof = model.nv
    dt = model.opt.timestep
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    centre = point - radius * e1
    q_target = np.array(q0, float)
    q_rest = np.array(q0, float)
    jacp = np.zeros((3, dof))
    jacr = np.zeros((3, dof))
    every = int(round(1.0 / (rate_hz * dt)))
    settle = 2.0
    steps = int((settle + seconds) / dt)
    qs, us, fs = [], [], []
    phase = rng.uniform(0, 2 * math.pi)
    yaw0 = None
    pad = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "pad")
    f_filt = 0.0
    for k in range(steps):
        t = k * dt
        p, r = _tool_frame(model, data, site)
        x_t, z_t = r[:, 0], r[:, 2]
        # The normal force on the pad from the contacts.
        f_n = 0.0
        for c in range(data.ncon):
            con = data.contact[c]
            if pad in (con.geom1, con.geom2):
                f6 = np.zeros(6)
                mujoco.mj_contactForce(model, data, c, f6)
                f_n += f6[0]
        # A person's hand: press to the force along the normal, keep the pad flat on the table,
        # move round the circle (after settling), optionally turn the tool about its axis.
        f_filt += (f_n - f_filt) * dt / 0.02
        v = 0.005 * (force - f_filt) / force * (-n)
        w_t = 2 * math.pi / circle_period
        if t > settle:
            rel = p - centre
            rel -= n * (n @ rel)
            dist = np.linalg.norm(rel)
            radial = rel / max(dist, 1e-9)
            tangent = np.cross(n, radial)
            v = v + radius * w_t * tangent + 2.0 * (radius - dist) * radial
        omega = 5.0 * np.cross(z_t, -n)
        yaw = math.atan2(float(e2 @ x_t), float(e1 @ x_t))
        if yaw0 is None:
            yaw0 = yaw
        if turn_deg > 0 and t > settle:
            a = math.radians(turn_deg)
            w = 2 * math.pi / turn_period
            s_t = t - settle
            target = yaw0 + a * math.sin(w * s_t + phase) - a * math.sin(phase)
            err = (target - yaw + math.pi) % (2 * math.pi) - math.pi
            omega = omega + (a * w * math.cos(w * s_t + phase) + 2.0 * err) * n
        else:
            err = (yaw0 - yaw + math.pi) % (2 * math.pi) - math.pi
            omega = omega + 2.0 * err * n
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        j = np.vstack([jacp, jacr])
        j_pinv = j.T @ np.linalg.inv(j @ j.T + 1e-6 * np.eye(6))
        qd = j_pinv @ np.concatenate([v, omega])
        qd += (np.eye(dof) - j_pinv @ j) @ (0.5 * (q_rest - data.qpos))
        q_target = q_target + qd * dt
        data.ctrl[:] = q_target
        mujoco.mj_step(model, data)
        if t >= settle and k % every == 0:
            qs.append(data.qpos.copy())
            us.append(data.qvel.copy())
            fs.append(f_n)
    return np.array(qs), np.array(us), n, np.array(fs)
