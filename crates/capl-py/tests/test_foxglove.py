"""What Foxglove's 3D panel reads from capl's MCAP files, checked with a third party's reader
(the `mcap` and `mcap-ros2-support` packages): every channel decodes, `/tf` and `/tf_static`
compose to capl's forward kinematics at every joint-state message, the markers are there and
the wiped loop drawn is the one the run reports."""

import json
from collections import defaultdict

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

import capl
from conftest import DEMOS, RECORDINGS, ROBOTS, ROOT, run_cli


def decoded(path):
    """`{topic: [(log_time, message)]}` of every message, decoded by mcap-ros2-support."""
    out = defaultdict(list)
    factory = DecoderFactory()
    decoders = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            if channel.message_encoding == "json":
                msg = json.loads(message.data)
            else:
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                msg = decoders[channel.id](message.data)
            out[channel.topic].append((message.log_time, msg))
    return out


def matrix(t):
    """4x4 of a geometry_msgs/Transform."""
    x, y, z, w = t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
    return m


def check_scene(path, chain, joint_topic="/capl/demo_000/joint_states"):
    """Checks a single-demonstration file: returns the decoded messages."""
    msgs = decoded(path)
    for topic in ["/robot_description", "/tf_static", "/tf", "/markers", joint_topic]:
        assert msgs[topic], f"{path}: no {topic}"
    assert "<robot" in msgs["/robot_description"][0][1].data
    parent = {
        x.child_frame_id: (x.header.frame_id, matrix(x.transform))
        for x in msgs["/tf_static"][0][1].transforms
    }
    joints = msgs[joint_topic]
    assert len(msgs["/tf"]) == len(joints), "one /tf message per joint-state message"
    worst = 0.0
    for (t_tf, tf), (t_js, js) in zip(msgs["/tf"], joints):
        assert t_tf == t_js
        for x in tf.transforms:
            stamp = x.header.stamp.sec * 10**9 + x.header.stamp.nanosec
            assert stamp == t_js, "transforms stamped as the joint state they belong to"
            parent[x.child_frame_id] = (x.header.frame_id, matrix(x.transform))
        pose = np.eye(4)
        link = chain.tip_link
        while link != chain.base_link:
            p, m = parent[link]
            pose = m @ pose
            link = p
        order = [list(js.name).index(n) for n in chain.joint_names]
        fk = chain.fk(np.asarray(js.position)[order])
        worst = max(worst, np.abs(pose[:3, 3] - fk[:3, 3]).max(), np.abs(pose[:3, :3] - fk[:3, :3]).max())
    assert worst < 1e-9, f"{path}: /tf is {worst} from FK"
    return msgs


@pytest.mark.parametrize("surface", ["panel", "sphere:0.45,0.0,-0.22,0.65"])
def test_a_simulated_run_carries_the_robot_its_frames_and_markers(capl_bin, lwr4, tmp_path, surface):
    model = tmp_path / "model.json"
    run_cli(capl_bin, "learn", DEMOS / "lwr4_wiping_turning.mcap", "-o", model)
    run = tmp_path / "run.mcap"
    report = json.loads(
        run_cli(capl_bin, "simulate", model, "--surface", surface, "--duration", "6", "--json", "-o", run)
    )
    msgs = check_scene(run, lwr4)
    scene = {m.ns: m for m in msgs["/markers"][0][1].markers}
    assert {"tool path", "surface", "wiped loop"} <= set(scene)
    assert len(scene["surface"].points) % 3 == 0 and len(scene["surface"].points) > 0
    loop = np.array([[p.x, p.y, p.z] for p in scene["wiped loop"].points])
    centre = np.asarray(report["loop_centre"])
    radii = np.linalg.norm(loop - centre, axis=1)
    assert np.allclose(radii, report["loop_radius_m"], rtol=1e-9, atol=1e-12), "the report's loop"
    tool = msgs["/markers/tool"]
    assert len(tool) == len(msgs["/tf"])
    kinds = {m.ns: m for m in tool[-1][1].markers}
    assert kinds["measured force"].header.frame_id == "wiping_tool_ft_sensor"
    status = msgs["/capl/status"]
    assert len(status) == len(msgs["/tf"])
    assert {s["mode"] for _, s in status} <= {"Approach", "Wipe", "Retreat", "Stopped", "Fault"}
    assert status[-1][1]["mode"] == report["final_mode"]
    normal = kinds["learnt normal"]
    a, b = (np.array([p.x, p.y, p.z]) for p in normal.points)
    assert abs(np.linalg.norm(b - a) - 0.15) < 1e-9


def test_an_imported_recording_carries_the_robot_and_its_frames(capl_bin, lwr4, tmp_path):
    out = tmp_path / "imported.mcap"
    run_cli(
        capl_bin,
        "import",
        RECORDINGS / "lwr4_wiping_session.mcap",
        "--urdf",
        ROBOTS / "kuka_lwr4plus.urdf",
        "--base",
        "lwr_link_0",
        "--tip",
        "wiping_tool_tip",
        "-o",
        out,
    )
    msgs = check_scene(out, lwr4)
    assert any(m.ns == "tool path" for m in msgs["/markers"][0][1].markers)


def test_shipped_datasets_draw_each_demonstration_under_its_own_prefix():
    msgs = decoded(DEMOS / "lwr4_wiping_3_tables.mcap")
    statics = msgs["/tf_static"][0][1].transforms
    roots = {x.child_frame_id for x in statics if x.header.frame_id == "world"}
    assert roots == {f"demo_{i:03}/lwr_link_0" for i in range(3)}
    per_demo = defaultdict(int)
    for _, tf in msgs["/tf"]:
        per_demo[tf.transforms[0].child_frame_id.split("/")[0]] += 1
    for i in range(3):
        assert per_demo[f"demo_{i:03}"] == len(msgs[f"/capl/demo_{i:03}/joint_states"])
    surfaces = [m for m in msgs["/markers"][0][1].markers if m.ns.startswith("demo_000/surface")]
    assert surfaces, "the annotated table"


def field(msg, path):
    """`msg.a.b` (attributes of decoded ROS messages, keys of JSON objects)."""
    for part in path:
        msg = msg[part] if isinstance(msg, dict) else getattr(msg, part)
    return msg


def test_the_shipped_layout_shows_what_a_run_holds(capl_bin, tmp_path):
    layout = json.loads((ROOT / "docs" / "foxglove" / "capl.json").read_text())
    panels = set(layout["configById"])
    assert {p.split("!")[0] for p in panels} == {"3D", "Plot", "StateTransitions"}

    def leaves(node):
        if isinstance(node, str):
            return {node}
        return leaves(node["first"]) | leaves(node["second"])

    assert leaves(layout["layout"]) == panels, "every panel is placed once"
    model = tmp_path / "model.json"
    run_cli(capl_bin, "learn", DEMOS / "lwr4_wiping_3_tables.mcap", "-o", model)
    run = tmp_path / "run.mcap"
    run_cli(capl_bin, "simulate", model, "--surface", "panel", "--duration", "3", "-o", run)
    msgs = decoded(run)
    three_d = layout["configById"]["3D!capl"]
    assert set(three_d["topics"]) <= set(msgs)
    frames = {x.child_frame_id for _, m in msgs["/tf_static"] for x in m.transforms}
    frames |= {x.header.frame_id for _, m in msgs["/tf"] for x in m.transforms}
    assert three_d["followTf"] in frames
    for panel, config in layout["configById"].items():
        for p in config.get("paths", []):
            topic, *path = p["value"].split(".")
            assert msgs.get(topic), f"{panel}: {topic} is not in a run"
            value = field(msgs[topic][-1][1], path)
            assert isinstance(value, (int, float, str)), f"{panel}: {p['value']} is {value!r}"


@pytest.mark.parametrize("name", ["lwr4", "ur5_like", "tracker"])
def test_a_dataset_written_from_python_with_its_chain_carries_the_scene(name, tmp_path):
    from conftest import load_chain, random_configurations

    chain = load_chain(name)
    rng = np.random.default_rng(len(name))
    q = random_configurations(chain, rng, 40)
    t = np.arange(40) * 0.02
    demo = capl.Demonstration("random", list(chain.joint_names), t, q, np.zeros_like(q))
    path = tmp_path / "ds.mcap"
    capl.write_dataset(str(path), [demo], chain=chain)
    msgs = check_scene(path, chain)
    assert len(msgs["/markers"][0][1].markers[0].points) == 40


def _ws_subscribe_all(addr, want, timeout=60.0):
    """A minimal client of the Foxglove WebSocket protocol (RFC 6455 by hand): subscribes to
    every advertised channel and returns `[(topic, log_time, payload)]` until `want` arrived."""
    import base64
    import os
    import socket
    import struct
    import time

    host, port = addr.rsplit(":", 1)
    s = socket.create_connection((host, int(port)), timeout=timeout)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
        ).encode()
    )
    buf = b""
    while b"\r\n\r\n" not in buf:
        buf += s.recv(4096)
    head, buf = buf.split(b"\r\n\r\n", 1)
    assert b" 101 " in head.split(b"\r\n")[0], head

    def read(n):
        nonlocal buf
        while len(buf) < n:
            chunk = s.recv(65536)
            if not chunk:
                raise EOFError
            buf += chunk
        out, buf = buf[:n], buf[n:]
        return out

    def frame():
        b0, b1 = read(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", read(2))[0]
        elif n == 127:
            n = struct.unpack(">Q", read(8))[0]
        return b0 & 0x0F, read(n)

    def send_text(text):
        data = text.encode()
        mask = os.urandom(4)
        header = bytes([0x81]) + (
            bytes([0x80 | len(data)]) if len(data) < 126 else bytes([0x80 | 126]) + struct.pack(">H", len(data))
        )
        s.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    topics, got, deadline = {}, [], time.time() + timeout
    while len(got) < want and time.time() < deadline:
        try:
            op, data = frame()
        except EOFError:
            break
        if op == 1:
            msg = json.loads(data)
            if msg.get("op") == "advertise":
                subs = []
                for c in msg["channels"]:
                    topics[c["id"]] = c["topic"]
                    subs.append({"id": c["id"], "channelId": c["id"]})
                send_text(json.dumps({"op": "subscribe", "subscriptions": subs}))
        elif op == 2 and data[0] == 1:
            sub, log_time = struct.unpack("<IQ", data[1:13])
            got.append((topics[sub], log_time, data[13:]))
        elif op == 8:
            break
    s.close()
    return got


def test_a_run_simulated_in_python_is_served_live_message_for_message(lwr4, tmp_path):
    import queue
    import threading

    model = capl.learn(lwr4, capl.read_dataset(str(DEMOS / "lwr4_wiping_3_tables.mcap")))
    panel = capl.Surface.sphere([0.45, 0.0, -0.22], 0.65)
    run = tmp_path / "run.mcap"
    report = capl.simulate(model, lwr4, panel, seconds=3.0, output=str(run))
    msgs = check_scene(run, lwr4)
    want = []
    with open(run, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            want.append((channel.topic, message.log_time, bytes(message.data)))
    ready, result = queue.Queue(), {}

    def serve():
        result["report"] = capl.serve_live(str(run), addr="127.0.0.1:0", wait=30.0, on_ready=ready.put)

    t = threading.Thread(target=serve)
    t.start()
    got = _ws_subscribe_all(ready.get(timeout=30), len(want))
    t.join(timeout=60)
    assert result["report"]["messages"] == len(want)
    assert sorted(got, key=lambda m: m[1]) == sorted(want, key=lambda m: m[1])
    assert len(msgs["/capl/status"]) == len(report["t"])
    with pytest.raises(Exception, match="no Foxglove client"):
        capl.serve_live(str(run), addr="127.0.0.1:0", wait=0.3)
