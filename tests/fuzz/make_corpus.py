#!/usr/bin/env python3
"""Writes the seed corpora of the libFuzzer targets (tests/fuzz/fuzz_*.cpp) into OUT/<target>/.

Seeds are built from files the repo ships (examples/data/example_run, worlds/*.yaml) and from small
hand-made valid inputs, so no binary blob is committed. Usage: make_corpus.py OUT_DIR
"""
import json
import pathlib
import struct
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
FF = "\f"  # the targets split one input into several files at form feeds


def head(path, lines):
    return "".join(path.read_text().splitlines(keepends=True)[:lines])


def safetensors(tensors, metadata=None):
    header, data = {}, b""
    for name, (shape, values) in tensors.items():
        raw = struct.pack("<%df" % len(values), *values)
        header[name] = {"dtype": "F32", "shape": shape, "data_offsets": [len(data), len(data) + len(raw)]}
        data += raw
    if metadata is not None:
        header["__metadata__"] = metadata
    text = json.dumps(header).encode()
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + data


def cdr_odometry(stamp_s, x, y, yaw_z, yaw_w):
    """nav_msgs/Odometry in ROS 2 CDR: 4-byte encapsulation header, alignment counted after it."""
    body = bytearray()

    def align(n):
        body.extend(b"\0" * (-len(body) % n))

    def string(text):
        align(4)
        raw = text.encode() + b"\0"
        body.extend(struct.pack("<I", len(raw)) + raw)

    body.extend(struct.pack("<iI", stamp_s, 0))
    string("odom")
    string("base_link")
    align(8)
    body.extend(struct.pack("<7d", x, y, 0, 0, 0, yaw_z, yaw_w) + struct.pack("<36d", *([0.0] * 36)))
    body.extend(struct.pack("<6d", 0.5, 0, 0, 0, 0, 0.1) + struct.pack("<36d", *([0.0] * 36)))
    return b"\0\1\0\0" + bytes(body)


def mcap(topic, schema, payloads):
    """A minimal MCAP file (ros2 profile): header, schema, channel, messages, data end, footer."""
    def record(op, content):
        return struct.pack("<BQ", op, len(content)) + content

    def string(text):
        return struct.pack("<I", len(text)) + text.encode()

    out = b"\x89MCAP0\r\n" + record(0x01, string("ros2") + string("mepnav make_corpus"))
    out += record(0x03, struct.pack("<H", 1) + string(schema) + string("ros2msg") + struct.pack("<I", 0))
    out += record(0x04, struct.pack("<HH", 1, 1) + string(topic) + string("cdr") + struct.pack("<I", 0))
    for i, payload in enumerate(payloads):
        t = 1700000000 * 10**9 + i * 10**8
        out += record(0x05, struct.pack("<HIQQ", 1, i, t, t) + payload)
    out += record(0x0F, struct.pack("<I", 0)) + record(0x02, struct.pack("<QQI", 0, 0, 0))
    return out + b"\x89MCAP0\r\n"


def ros1_bag_seed():
    """A small ROS 1 bag written by python3-rosbag when it is installed (else None)."""
    try:
        import rosbag
        from geometry_msgs.msg import Twist
    except ImportError:
        return None
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        path = pathlib.Path(d) / "s.bag"
        with rosbag.Bag(str(path), "w") as bag:
            import rospy
            for i in range(3):
                m = Twist()
                m.linear.x, m.angular.z = 0.5, 0.1 * i
                bag.write("/cmd_vel", m, rospy.Time(1700000000 + i))
        return path.read_bytes()


def main():
    out = pathlib.Path(sys.argv[1])
    seeds = {name: [] for name in ("run_log", "labels", "config", "world", "safetensors", "actions", "bag")}

    run = ROOT / "examples" / "data" / "example_run"
    for n in (3, 12):
        seeds["run_log"].append(FF.join([head(run / "odometry.csv", n), head(run / "commands.csv", n),
                                         "t,file\n0.0,images/a.png\n0.1,images/a.png\n", (run / "run.yaml").read_text()]))
    seeds["run_log"].append(FF.join(["#t,x,y,yaw\r\n0,0,0,0\r\n0,1,1,1\r\n", "t,v,omega\n0,1,0\n# c\n1,1,0\n",
                                     "t,file\n1,images/a.png\n", "robot: test\n"]))

    images = "a.png,b.png"
    labels = "run,segment,t,tau,x0,y0,yaw0,v_0,omega_0,v_1,omega_1,image_0,image_1\n"
    labels += "".join("r%d,%d,%g,%g,0.5,-1,0.25,1,0.1,0.9,-0.2,%s\n" % (k % 2, k // 3, 0.1 * k, 0.01 * k, images)
                      for k in range(6))
    seeds["labels"].append(labels)
    rows = labels.splitlines()
    seeds["labels"].append("\n".join([rows[0] + ",source"] + [r + ",executed" for r in rows[1:]] +
                                     [rows[1] + ",counterfactual"]) + "\n")
    cache = b"MEPNAVIC" + struct.pack("<IIIQ", 1, 8, 8, 1) + struct.pack("<I", 5) + b"a.png" + struct.pack("<Qq", 80, 0)
    seeds["labels"].append(labels + FF + (cache + bytes(192)).decode("latin-1"))

    seeds["config"].append("")
    seeds["config"].append("model:\n  dt: 0.1\n  v_max: 0.8\n  omega_max: 1.0\nplanner:\n  samples: 64\n"
                           "  noise_std: [0.5, 0.5]\n  smoothing: 0.5\nnetwork:\n  conv_channels: [8, 8]\n"
                           "  conv_kernels: [3, 3]\n  conv_strides: [2, 2]\n  head_hidden: [16]\n  path_layers: [2, 1]\n"
                           "  path_heights: [0, 0.6]\n  path_offsets: [-0.3, 0.3]\nlabel:\n"
                           "  horizon: 10\n  error_norm: position\n")
    seeds["config"].append("train: {lr: 0.001, batch: 8, epochs: 2}\nreward: {form: paper, alpha: 1}\n"
                           "sim: {physics_dt: 0.01, counterfactual_sequences: 4, counterfactual_smoothing: 0.3, counterfactual_smoothing_points: 3, counterfactual_favourites: 2}\ncamera: {image_width: 64, image_height: 48}\n"
                           "calibrate: {loss: huber, delay_bounds: [0, 0.5]}\nnavigator: {goal_radius: 0.5, stuck_time: 1.5, contact_radius: 0.8}\n")

    for world in sorted((ROOT / "worlds").glob("*.yaml")):
        seeds["world"].append(world.read_text())
    seeds["world"].append("bounds: [-10, -10, 10, 10]\nstart: [0, 0, 0]\nterrain:\n"
                          "  - {type: mud, polygon: [[1, 1], [3, 1], [2, 4]]}\n"
                          "  - {type: tall_grass, circle: {center: [-3, 0], radius: 2}}\n"
                          "obstacles:\n  - {type: tree, center: [5, 5], radius: 0.3}\n"
                          "regions: {a: [-9, -9, 0, 0]}\nwaypoints: [[2, 2]]\n"
                          "generate:\n  - {region: a, seed: 2, shrubs: 3, rocks: 2, tall_grass: 2}\n"
                          "terrain_types:\n  mud: {speed_factor: 0.5, color: [10, 20, 30]}\n")

    seeds["safetensors"].append(safetensors({"a": ([2, 2], [1, 2, 3, 4]), "b": ([3], [0.5, -1, 2])},
                                            {"format": "pt", "horizon": "4"}))
    seeds["safetensors"].append(safetensors({"e": ([0], []), "w": ([1, 1, 1], [7])}))
    seeds["safetensors"].append(safetensors({}))

    seeds["actions"].append("v_0,omega_0,v_1,omega_1,v_2,omega_2\n0.5,0,0.5,0.1,0.5,0.2\n0,0,0,0,0,0\n")
    seeds["actions"].append("omega_2,v_2,omega_1,v_1,omega_0,v_0,extra\n1,1,1,1,1,1,x\n")

    # Bags: two hand-made MCAP files and, with python3-rosbag, a ROS 1 bag. The rosbag2 fixtures of
    # ../shared/data (third-party, not copied) are passed to the fuzzer as a second seed directory.
    odometry = [cdr_odometry(1700000000 + i, 0.1 * i, 0, 0, 1) for i in range(3)]
    seeds["bag"].append(mcap("/odom", "nav_msgs/msg/Odometry", odometry))
    seeds["bag"].append(mcap("/cmd_vel", "geometry_msgs/msg/Twist", [b"\0\1\0\0" + struct.pack("<6d", 0.5, 0, 0, 0, 0, 0.2)]))
    ros1 = ros1_bag_seed()
    if ros1 is not None:
        seeds["bag"].append(ros1)

    for name, items in seeds.items():
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        for i, item in enumerate(items):
            (d / ("seed%02d" % i)).write_bytes(item if isinstance(item, bytes) else item.encode("latin-1"))
    print("seed corpora in", out, {k: len(v) for k, v in seeds.items()})


if __name__ == "__main__":
    main()
