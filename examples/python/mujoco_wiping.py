"""Wiping in MuJoCo, a simulator independent of capl: demonstrations recorded there, and a
learnt policy run there in closed loop with capl's controller.

The arm is built from a URDF's joints (a mass at every joint, gravity compensated), driven
through position servos (kp 2000, kv 200: a 0.1 s tracking lag); the tool is a compliant pad
behind a force/torque sensor at the flange, which reads the pad's weight too. A scripted
demonstrator, using MuJoCo's own kinematics and contact forces, presses the pad onto a tilted
table, keeps it aligned with the table, wipes circles and optionally turns the tool about its
axis; the recording is what a robot logs: joint positions and measured joint velocities.
`run_policy` runs a capl model on a tilted table or a sphere: capl's controller reads the
sensor (with noise) and streams joint velocities, integrated into the servos' position targets
a few milliseconds late, as on a position-interface robot.

Run it as a script to record, learn and run on the shipped LWR 4+ (`python
examples/python/mujoco_wiping.py`); adapt `arm_mjcf` to your own MJCF model (its servos, tool
and sensor) before you run a policy on hardware.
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


#: The servos' gains (N m/rad, N m s/rad): a tracking lag of KV / KP seconds.
KP, KV = 2000.0, 200.0
#: The pad: half spacing of its contact balls and their radius (m), mass (kg), stiffness (N/m:
#: 4 mm of give at 10 N) and damping (N s/m); the whole tool's mass (kg); the sensor sits
#: SENSOR_OFFSET (m) behind the tool point.
PAD_HALF, PAD_BALL, PAD_MASS, PAD_K, PAD_C = 0.018, 0.004, 0.05, 2500.0, 20.0
PAD_GRID = [(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)]
#: The disc of the grid's second moment (6 of 9 balls at ±PAD_HALF per axis): r²/4 = (2/3) a².
PAD_RADIUS = math.sqrt(8.0 / 3.0) * PAD_HALF
#: The control period (s) and MuJoCo steps per period (a 1 ms step is too coarse for the
#: pad's stiff contact: it biases the mean force).
CONTROL_DT, SUBSTEPS = 0.001, 4
TOOL_MASS, SENSOR_OFFSET = 0.25, 0.06
#: The tool's centre of mass from the sensor along the tool axis (m).
TOOL_COM = ((TOOL_MASS - PAD_MASS) * 0.02 + PAD_MASS * (SENSOR_OFFSET - PAD_BALL)) / TOOL_MASS


def arm_mjcf(
    urdf_path, base, tip, table_normal, table_point, damping_ratio=1.0, time_const=0.01, sphere=None
):
    """MJCF of the URDF chain `base -> tip` on a table through `table_point` with unit normal
    `table_normal` (towards the arm), or with `sphere=radius` on a sphere of that radius
    touching the table's plane at `table_point`. The pad's contact is soft: `time_const` and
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
    # The tool: a rigid holder on the F/T sensor SENSOR_OFFSET behind the tool point, and a
    # sponge pad whose face is the tool point at rest, on springs: PAD_K N/m along the tool
    # axis, PAD_K·r²/4 N m/rad about the face's axes (r = PAD_RADIUS). The face touches through
    # a 3 x 3 grid of small balls PAD_HALF apart (steadier contacts than a box's corners). No
    # gravity compensation on the tool: the sensor reads its weight.
    r2 = PAD_RADIUS**2
    c = PAD_C * damping_ratio
    pad = (
        '<site name="tool" pos="0 0 0" size="0.005"/>'
        f'<body name="ft_tool" pos="0 0 {-SENSOR_OFFSET}">'
        '<site name="ft" pos="0 0 0" size="0.005"/>'
        f'<geom type="cylinder" size="0.02 0.02" pos="0 0 0.02" mass="{TOOL_MASS - PAD_MASS}" '
        'contype="0" conaffinity="0"/>'
        f'<body name="pad_body" pos="0 0 {SENSOR_OFFSET}">'
        f'<joint name="pad_z" type="slide" axis="0 0 1" stiffness="{PAD_K}" damping="{c}"/>'
        f'<joint name="pad_rx" type="hinge" axis="1 0 0" stiffness="{PAD_K * r2 / 4}" damping="{c * r2 / 4}"/>'
        f'<joint name="pad_ry" type="hinge" axis="0 1 0" stiffness="{PAD_K * r2 / 4}" damping="{c * r2 / 4}"/>'
        + "".join(
            f'<geom name="pad{k}" type="sphere" size="{PAD_BALL}" '
            f'pos="{x * PAD_HALF} {y * PAD_HALF} {-PAD_BALL}" mass="{PAD_MASS / 9}" '
            f'friction="0.3 0.005 0.0001" solref="{time_const} 1" contype="1" conaffinity="1"/>'
            for k, (x, y) in enumerate(PAD_GRID)
        )
        + "</body></body>"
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
        f'<position joint="{j.get("name")}" kp="{KP}" kv="{KV}" ctrlrange="-6.3 6.3"/>'
        for j in chain
        if j.get("type") in ("revolute", "continuous", "prismatic")
    )
    if sphere is not None:
        c = np.asarray(table_point, float) - sphere * n
        surface = (
            f'<geom name="table" type="sphere" size="{sphere}" pos="{c[0]} {c[1]} {c[2]}" '
            'friction="0.3 0.005 0.0001" contype="1" conaffinity="1"/>'
        )
    else:
        surface = (
            f'<geom name="table" type="box" size="0.4 0.4 0.05" pos="{centre[0]} {centre[1]} {centre[2]}" '
            f'quat="{q[0]} {q[1]} {q[2]} {q[3]}" friction="0.3 0.005 0.0001" contype="1" conaffinity="1"/>'
        )
    return f"""<mujoco>
  <compiler angle="radian"/>
  <option timestep="{CONTROL_DT / SUBSTEPS}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <worldbody>
    {surface}
    <body name="{base}">{arm}</body>
  </worldbody>
  <actuator>{actuators}</actuator>
  <sensor><force site="ft"/><torque site="ft"/></sensor>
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
    pd.qpos[: len(q0)] = q0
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
    dof = len(q0)
    data.qpos[:dof] = q0
    data.ctrl[:] = q0
    mujoco.mj_forward(model, data)
    dt = CONTROL_DT
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    centre = point - radius * e1
    q_target = np.array(q0, float)
    q_rest = np.array(q0, float)
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    every = int(round(1.0 / (rate_hz * dt)))
    settle = 2.0
    steps = int((settle + seconds) / dt)
    qs, us, fs = [], [], []
    phase = rng.uniform(0, 2 * math.pi)
    yaw0 = None
    f_filt = 0.0
    for k in range(steps):
        t = k * dt
        p, r = _tool_frame(model, data, site)
        x_t, z_t = r[:, 0], r[:, 2]
        # The normal force on the pad from the contacts.
        f_n = _pad_force(model, data)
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
        j = np.vstack([jacp, jacr])[:, :dof]
        j_pinv = j.T @ np.linalg.inv(j @ j.T + 1e-6 * np.eye(6))
        qd = j_pinv @ np.concatenate([v, omega])
        qd += (np.eye(dof) - j_pinv @ j) @ (0.5 * (q_rest - data.qpos[:dof]))
        q_target = q_target + qd * dt
        data.ctrl[:] = q_target
        mujoco.mj_step(model, data, SUBSTEPS)
        if t >= settle and k % every == 0:
            qs.append(data.qpos[:dof].copy())
            us.append(data.qvel[:dof].copy())
            fs.append(f_n)
    return np.array(qs), np.array(us), n, np.array(fs)


def _tilted_normal(r0, tilt_rpy):
    roll, pitch = tilt_rpy
    rx = np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]])
    ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
    n = ry @ rx @ (-r0[:, 2])
    return n / np.linalg.norm(n)


def start_frame(urdf_path, base, tip, q0):
    """The tool point and rotation at `q0` (MuJoCo's kinematics)."""
    probe = mujoco.MjModel.from_xml_string(arm_mjcf(urdf_path, base, tip, [0, 0, 1], [0, 0, -5]))
    pd = mujoco.MjData(probe)
    pd.qpos[: len(q0)] = q0
    mujoco.mj_forward(probe, pd)
    site = mujoco.mj_name2id(probe, mujoco.mjtObj.mjOBJ_SITE, "tool")
    return _tool_frame(probe, pd, site)


def scene(urdf_path, base, tip, q0, surface, gap=0.01):
    """The surface `gap` below the tool at `q0`: `("plane", (roll, pitch))` a table tilted about
    the tool point, `("sphere", radius)` a sphere whose top is there. Returns the MJCF, the
    surface's normal at that point (towards the arm) and the point."""
    p0, r0 = start_frame(urdf_path, base, tip, q0)
    kind, arg = surface
    if kind == "plane":
        n = _tilted_normal(r0, arg)
        point = p0 - gap * n
        return arm_mjcf(urdf_path, base, tip, n, point), n, point
    n = -r0[:, 2]
    point = p0 - gap * n
    return arm_mjcf(urdf_path, base, tip, n, point, sphere=arg), n, point


def contact_stiffness(urdf_path, base, tip, q0, steps=(5.0, 15.0)):
    """The pad's normal stiffness on a table (N/m), measured as a user measures a tool: pressed
    at two forces, the force difference over the depth difference."""
    xml, n, point = scene(urdf_path, base, tip, q0, ("plane", (0.0, 0.0)), gap=0.0)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    dof = len(q0)
    data.qpos[:dof] = q0
    mujoco.mj_forward(model, data)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tool")
    jacp = np.zeros((3, model.nv))
    depth = []
    for f in steps:
        # Push the tool point down with a Cartesian force f through the servos' targets.
        q_target = np.array(q0, float)
        for _ in range(3000):
            mujoco.mj_jacSite(model, data, jacp, None, site)
            force = _pad_force(model, data)
            v = 0.005 * (f - force) / f * (-n)
            q_target = q_target + np.linalg.pinv(jacp[:, :dof]) @ v * CONTROL_DT
            data.ctrl[:] = q_target
            mujoco.mj_step(model, data, SUBSTEPS)
        depth.append((float(n @ (point - data.site_xpos[site])), _pad_force(model, data)))
    (d1, f1), (d2, f2) = depth
    return (f2 - f1) / (d2 - d1)


def _pad_force(model, data):
    """The normal force on the pad from its contacts (N)."""
    pads = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"pad{k}") for k in range(len(PAD_GRID))}
    total = 0.0
    f6 = np.zeros(6)
    for c in range(data.ncon):
        con = data.contact[c]
        if con.geom1 in pads or con.geom2 in pads:
            mujoco.mj_contactForce(model, data, c, f6)
            total += f6[0]
    return total


def fit_circle(points, normal):
    """Centre and radius of the least-squares circle of `points` in the plane of `normal`."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    mean = points.mean(axis=0)
    x, y = (points - mean) @ e1, (points - mean) @ e2
    a = np.column_stack([x, y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(a, -(x * x + y * y), rcond=None)
    cx, cy = -sol[0] / 2, -sol[1] / 2
    return mean + cx * e1 + cy * e2, float(np.mean(np.hypot(x - cx, y - cy)))


def run_policy(
    model,
    chain,
    urdf_path,
    base,
    tip,
    q0,
    surface,
    seconds=20.0,
    f_c=10.0,
    seed=0,
    latency_steps=3,
    stiffness=None,
    force_noise=0.05,
    torque_noise=0.002,
    **settings,
):
    """Runs the capl `model` in MuJoCo on `surface` (see `scene`) for `seconds` at 1 kHz with
    capl's force controller, configured as a user configures it for this robot: the servos'
    bandwidth `KP / (2π KV)`, the latency (`latency_steps` ms of command delay plus the control
    period), the pad's stiffness (`stiffness`, measured by `contact_stiffness` when not given)
    and size, the tool's mass and centre of mass; `settings` override any controller
    parameter. Returns the run's measures: `contact_fraction` (from 1 s after the first
    contact), `force_rmse` (N, the true pad force against f_c, same window; `force_rmse_20ms` of
    its 20 ms mean), `misalignment_rms_deg`,
    `peak_force` (N, after the first contact), `loop_centre`, `loop_radius` (m, the tool path
    from 2 s after the first contact), `modes` (the set of modes after the approach), `final_mode`,
    `max_command_step` (rad/s) and `settings` (what the controller was given)."""
    import capl

    rng = np.random.default_rng(seed)
    xml, n, point = scene(urdf_path, base, tip, q0, surface)
    mj = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(mj)
    dof = len(q0)
    data.qpos[:dof] = q0
    data.ctrl[:] = q0
    mujoco.mj_forward(mj, data)
    dt = CONTROL_DT
    if stiffness is None:
        stiffness = contact_stiffness(urdf_path, base, tip, q0)
    config = dict(
        f_c=f_c,
        servo_bandwidth_hz=KP / (2 * math.pi * KV),
        latency=(latency_steps + 1) * dt,
        contact_stiffness=stiffness,
        # A square of half side a presses like a disc of radius 2a/√3 (the same second moment).
        contact_radius=PAD_RADIUS,
        tool_mass=TOOL_MASS,
        tool_com=TOOL_COM,
        d_s=SENSOR_OFFSET,
    )
    config.update(settings)
    ctl = capl.Controller(model, chain, task="force", **config)
    site = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, "tool")
    sphere_centre = None if surface[0] == "plane" else point - surface[1] * n
    q_target = np.array(q0, float)
    pending = [np.zeros(len(q0))] * latency_steps
    first = None
    forces, mis, tool, modes, sensed = [], [], [], [], []
    last_u = np.zeros(len(q0))
    max_step = 0.0
    steps = int(round(seconds / dt))
    for k in range(steps):
        t = k * dt
        # The sensor: what the environment exerts on the tool (MuJoCo's force/torque sensor
        # gives what the tool exerts on the flange's side), plus noise.
        reading = -np.concatenate([data.sensordata[0:3], data.sensordata[3:6]])
        reading[:3] += force_noise * rng.standard_normal(3)
        reading[3:] += torque_noise * rng.standard_normal(3)
        cmd = ctl.step(data.qpos[:dof].copy(), reading, dt)
        u = np.asarray(cmd["u"])
        max_step = max(max_step, float(np.abs(u - last_u).max()))
        last_u = u
        pending.append(u)
        q_target = q_target + pending.pop(0) * dt
        data.ctrl[:] = q_target
        mujoco.mj_step(mj, data, SUBSTEPS)
        force = _pad_force(mj, data)
        if first is None and force > 0.0:
            first = t
        p, r = _tool_frame(mj, data, site)
        normal = n if sphere_centre is None else (p - sphere_centre) / np.linalg.norm(p - sphere_centre)
        angle = math.degrees(math.acos(min(1.0, float(-r[:, 2] @ normal))))
        forces.append(force)
        mis.append(angle)
        tool.append(p)
        modes.append(cmd["mode"])
        sensed.append(f_c - cmd["e_f"][0] if cmd["mode"] == "wipe" else float("nan"))
    t = np.arange(steps) * dt
    forces, mis, tool = np.array(forces), np.array(mis), np.array(tool)
    out = dict(settings=config, final_mode=modes[-1], max_command_step=max_step, t=t, force=forces, misalignment=mis, mode=modes, sensed=np.array(sensed))
    if first is None:
        out.update(contact_fraction=0.0, modes=set(modes))
        return out
    window = t > first + 1.0
    wiping = (t > first + 2.0) & np.array([m == "wipe" for m in modes])
    centre, radius = fit_circle(tool[wiping], n) if wiping.sum() > 10 else (None, float("nan"))
    # The force over 20 ms (what the loop acts on; MuJoCo's stiff contacts chatter above 50 Hz).
    smooth = np.convolve(forces, np.ones(20) / 20, mode="same")
    out.update(
        contact_fraction=float((forces[window] > 0).mean()),
        force_rmse=float(np.sqrt(((forces[window] - f_c) ** 2).mean())),
        force_rmse_20ms=float(np.sqrt(((smooth[window][:-20] - f_c) ** 2).mean())),
        misalignment_rms_deg=float(np.sqrt((mis[window] ** 2).mean())),
        peak_force=float(forces[t >= first].max()),
        loop_centre=centre,
        loop_radius=radius,
        modes={m for m, tt in zip(modes, t) if tt > first},
        first_contact=first,
    )
    return out


def main():
    """On both shipped arms: record three tables, learn, run the policy on a training tilt, an
    unseen tilt and a sphere, and print what happened next to capl-sim's prediction."""
    import pathlib

    import capl

    root = pathlib.Path(__file__).resolve().parents[2]
    q0 = [0.0, 0.0, 0.0, math.pi / 2, 0.0, -math.pi / 2, 0.0]
    tables = [(0.2, -0.15), (-0.25, 0.1), (0.1, 0.25)]
    for urdf_name, base in [("kuka_lwr4plus.urdf", "lwr_link_0"), ("kuka_iiwa7_r800.urdf", "iiwa_link_0")]:
        urdf = str(root / "datasets" / "robots" / urdf_name)
        tip = "wiping_tool_tip"
        chain = capl.Chain.from_urdf(urdf, base, tip)
        demos, radii = [], []
        for i, tilt in enumerate(tables):
            q, u, n, _ = record_wiping(urdf, base, tip, q0, tilt, seconds=12.0, seed=i + 1, turn_deg=30.0)
            radii.append(fit_circle(chain.fk(q)[:, :3, 3], n)[1])
            demos.append(capl.Demonstration(f"table {i}", chain.joint_names, np.arange(len(q)) * 0.01, q, u))
        model = capl.learn(chain, demos)
        stiffness = contact_stiffness(urdf, base, tip, q0)
        print(f"{urdf_name}: pad stiffness {stiffness:.0f} N/m, demonstrated circles {np.mean(radii) * 100:.2f} cm")
        for surface in [("plane", tables[0]), ("plane", (0.0, 0.3)), ("sphere", 0.65)]:
            r = run_policy(model, chain, urdf, base, tip, q0, surface, stiffness=stiffness)
            s = predict_in_capl(model, chain, urdf, base, tip, q0, surface, stiffness=stiffness)
            print(
                f"  {surface[0]} {surface[1]}: contact {r['contact_fraction']:.3f}, force RMSE "
                f"{r['force_rmse']:.2f} N ({r['force_rmse_20ms']:.2f} N over 20 ms; capl-sim "
                f"{s['force_rmse']:.2f}), peak {r['peak_force']:.1f} N, misalignment "
                f"{r['misalignment_rms_deg']:.2f}° (capl-sim {s['misalignment_rms_deg']:.2f}°), loop "
                f"radius {r['loop_radius'] * 100:.2f} cm (capl-sim {s['loop']['radius'] * 100:.2f}), "
                f"final mode {r['final_mode']}"
            )




def predict_in_capl(model, chain, urdf_path, base, tip, q0, surface, seconds=20.0, f_c=10.0, seed=0,
                    latency_steps=3, stiffness=PAD_K, **settings):
    """The same run in capl-sim (`capl.simulate`) with this robot's settings: a velocity
    servo with the position servos' lag `KV / KP`, the latency, the pad's stiffness, damping
    and size, the tool. Returns `capl.simulate`'s report."""
    import capl

    _, n, point = scene(urdf_path, base, tip, q0, surface)
    if surface[0] == "plane":
        surf = capl.Surface.plane(point, n)
    else:
        surf = capl.Surface.sphere(point - surface[1] * n, surface[1])
    robot = dict(
        time_constant=KV / KP,
        latency=latency_steps * CONTROL_DT,
        contact_stiffness=stiffness,
        contact_damping=PAD_C,
        contact_radius=PAD_RADIUS,
        tool_mass=TOOL_MASS,
        tool_com=TOOL_COM,
    )
    return capl.simulate(model, chain, surf, q0=q0, seconds=seconds, seed=seed + 1, servo="velocity",
                         robot=robot, f_c=f_c, d_s=SENSOR_OFFSET, **settings)


if __name__ == "__main__":
    main()
