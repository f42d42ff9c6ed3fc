# Regenerate with: pip install mcap mcap-ros2-support && python make_python_bag.py python_mcap_ros2_joint_states.mcap
# Writes tests/data/python_mcap_ros2_joint_states.mcap with the mcap-ros2-support writer
# (Foxglove's Python implementation), an independent check of capl's ROS 2 reader.
import math, sys
from mcap_ros2.writer import Writer
SEP = "=" * 80
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
TIME = "int32 sec\nuint32 nanosec\n"
JS = ("std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
      f"{SEP}\nMSG: std_msgs/Header\n{HEADER}{SEP}\nMSG: builtin_interfaces/Time\n{TIME}")
WS = ("std_msgs/Header header\ngeometry_msgs/Wrench wrench\n"
      f"{SEP}\nMSG: std_msgs/Header\n{HEADER}{SEP}\nMSG: builtin_interfaces/Time\n{TIME}"
      f"{SEP}\nMSG: geometry_msgs/Wrench\nVector3 force\nVector3 torque\n"
      f"{SEP}\nMSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n")
names = ["lwr_joint_%d" % j for j in (3, 1, 2, 4, 5, 7, 6)]
with open(sys.argv[1], "wb") as f:
    w = Writer(f)
    js = w.register_msgdef("sensor_msgs/msg/JointState", JS)
    ws = w.register_msgdef("geometry_msgs/msg/WrenchStamped", WS)
    t0 = 1_700_000_000 * 10**9
    for k in range(100):
        t = t0 + k * 10_000_000
        ts = (t - t0) * 1e-9
        jn = [int(n.split("_")[-1]) - 1 for n in names]
        msg = {"header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": ""},
               "name": names,
               "position": [math.sin(0.5 * ts + j) for j in jn],
               "velocity": [0.5 * math.cos(0.5 * ts + j) for j in jn],
               "effort": []}
        w.write_message("/lwr/joint_states", js, msg, log_time=t, publish_time=t)
        wm = {"header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "ati_gamma"},
              "wrench": {"force": {"x": ts, "y": 0.0, "z": -5.0}, "torque": {"x": 0.0, "y": 0.01, "z": 0.0}}}
        w.write_message("/ft/wrench", ws, wm, log_time=t + 1000, publish_time=t)
    w.finish()
