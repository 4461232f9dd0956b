#!/usr/bin/env python3
"""Waits for the gridcore node's output and checks it against the layers that `semgrid layers`
wrote for the same scan.
Usage: check_grids.py EXPECTED.npy PREFIX FRAME_ID TIMEOUT_S [hostile] [CLASSES.npy]
With `hostile` (the publisher's hostile mode) it also needs the layers of the row-padded cloud
(frame FRAME_ID + '_padded') equal to the scan's, good clouds after the bad ones, and nothing
published for any bad cloud (frame 'bad'). With CLASSES.npy (what `semgrid predict` wrote for
the same scan, uint8 (501, 1001)) the node runs a model: its semantic OccupancyGrid must hold
those class ids in every cell and its semantic image their colours. The per-stage processing
times must come too (positive milliseconds).
Prints 'N passed, M failed' and exits non-zero on any failure."""
import math
import re
import struct
import sys

import rospy
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import Image
from std_msgs.msg import Float32MultiArray, Float64

ROWS, COLS, LAYERS = 501, 1001, 5
NAMES = ["intensity", "min_detected_height", "max_detected_height", "observability", "min_observed_height"]
# SemanticKITTI's colours (RGB) of classes 0-11: car, person, bicycle, bicyclist, road,
# sidewalk, other-ground, building, fence, vegetation, trunk, terrain.
COLOURS = [(100, 150, 245), (255, 30, 30), (100, 230, 245), (255, 40, 200), (255, 0, 255), (75, 0, 75),
           (175, 0, 75), (255, 200, 0), (255, 120, 50), (0, 175, 0), (135, 60, 0), (150, 240, 80)]
STAGES = ["processing", "check", "layers", "publish"]


def read_npy(path, descr, shape):
    raw = open(path, "rb").read()
    assert raw[:6] == b"\x93NUMPY", "not an .npy file"
    hlen = struct.unpack("<H", raw[8:10])[0]
    header = raw[10:10 + hlen].decode()
    got = tuple(int(v) for v in re.search(r"'shape': \(([^)]*)\)", header).group(1).replace(" ", "").split(",") if v)
    assert "'%s'" % descr in header and got == shape, header
    return raw[10 + hlen:]


def read_npy_f32(path):
    return struct.unpack("<%df" % (LAYERS * ROWS * COLS), read_npy(path, "<f4", (LAYERS, ROWS, COLS)))


def scale(layer, v):
    if math.isnan(v):
        return -1
    t = v * 100.0 if layer == 0 else (v if layer == 3 else (v + 3.0) / 6.0 * 100.0)
    return int(math.floor(min(100.0, max(0.0, t)) + 0.5))


def same(a, b):
    return (math.isnan(a) and math.isnan(b)) or a == b


def main():
    expected_path, prefix, frame, timeout = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
    hostile = "hostile" in sys.argv[5:]
    classes_path = next((a for a in sys.argv[5:] if a.endswith(".npy")), None)
    expected = read_npy_f32(expected_path)
    classes = read_npy(classes_path, "|u1", (ROWS, COLS)) if classes_path else None
    rospy.init_node("check_grids", anonymous=True)
    results = []

    def check(ok, what):
        results.append(ok)
        print(("ok   " if ok else "FAIL ") + what, flush=True)

    # Every layers message, by frame id, in the order they come.
    seen = []
    rospy.Subscriber(prefix + "/layers", Float32MultiArray, lambda m: seen.append(m), queue_size=100)
    # The frame id travels only in the OccupancyGrids' headers: record those of one layer.
    frames = []
    rospy.Subscriber(prefix + "/" + NAMES[0], OccupancyGrid, lambda g: frames.append(g.header.frame_id), queue_size=100)
    times = {}
    for stage in STAGES + (["segment"] if classes else []):
        rospy.Subscriber("/gridcore/debug/%s_time_ms" % stage, Float64,
                         lambda m, s=stage: times.setdefault(s, []).append(m.data), queue_size=100)
    wanted = {frame, frame + "_padded"} if hostile else {frame}
    deadline = rospy.Time.now() + rospy.Duration(timeout)
    # In hostile mode, wait for a padded cloud and for a good cloud after it (after bad ones).
    while not rospy.is_shutdown() and rospy.Time.now() < deadline:
        if wanted <= set(frames) and (not hostile or frames[-1] == frame and len(frames) >= 3):
            break
        rospy.sleep(0.1)
    check(wanted <= set(frames), "grids published for frames %s (got %s)" % (sorted(wanted), sorted(set(frames))))
    if hostile:
        check("bad" not in frames, "no grid published for a malformed cloud")
    check(len(seen) > 0, "raw layers published")
    if not seen:
        print("ros: %d passed, %d failed" % (results.count(True), results.count(False)))
        sys.exit(1)
    # Every raw layers message equals the scan's: the plain cloud and the padded one alike.
    for k, raw in enumerate(list(seen)[-6:]):
        check([d.size for d in raw.layout.dim] == [LAYERS, ROWS, COLS], "raw layers %d have dims 5 x 501 x 1001" % k)
        check(len(raw.data) == len(expected), "raw layers %d have 5 * 501 * 1001 values" % k)
        differ = sum(1 for a, b in zip(raw.data, expected) if not same(a, b))
        check(differ == 0, "raw layers %d equal `semgrid layers` (%d values differ)" % (k, differ))
    for l, name in enumerate(NAMES):
        g = rospy.wait_for_message(prefix + "/" + name, OccupancyGrid, timeout=timeout)
        check(g.header.frame_id in wanted, "%s: frame id %r" % (name, g.header.frame_id))
        check((g.info.width, g.info.height) == (COLS, ROWS) and abs(g.info.resolution - 0.1) < 1e-6, "%s: 1001 x 501 cells of 0.1 m" % name)
        # OccupancyGrid row 0 is -y: gridcore row 500. Unknown (-1) exactly where there is no data.
        known = sum(1 for v in g.data if v >= 0)
        if l == 3:
            want = sum(1 for v in expected[3 * ROWS * COLS:4 * ROWS * COLS] if v > 0)
            known = sum(1 for v in g.data if v > 0)
        else:
            want = sum(1 for v in expected[l * ROWS * COLS:(l + 1) * ROWS * COLS] if not math.isnan(v))
        check(known == want, "%s: %d cells with data, expected %d" % (name, known, want))
        # Every cell, scaled as the node documents, rows flipped (OccupancyGrid row 0 is -y).
        off = 0
        for r in range(ROWS):
            src = expected[l * ROWS * COLS + r * COLS:l * ROWS * COLS + (r + 1) * COLS]
            dst = g.data[(ROWS - 1 - r) * COLS:(ROWS - r) * COLS]
            for v, og in zip(src, dst):
                want = scale(l, v)
                # The node scales in float32, this check in float64: allow one step at a rounding edge.
                if (want == -1) != (og == -1) or abs(want - og) > 1:
                    off += 1
        check(off == 0, "%s: every cell scaled and row-flipped as documented (%d differ)" % (name, off))
    for stage in STAGES + (["segment"] if classes else []):
        got = times.get(stage, [])
        check(len(got) > 0 and all(t > 0 for t in got), "debug/%s_time_ms published, positive (%d messages, last %s)"
              % (stage, len(got), got[-1] if got else None))
    if classes:
        g = rospy.wait_for_message(prefix + "/semantic", OccupancyGrid, timeout=timeout)
        check(g.header.frame_id in wanted, "semantic: frame id %r" % g.header.frame_id)
        check((g.info.width, g.info.height) == (COLS, ROWS), "semantic: 1001 x 501 cells")
        off = sum(1 for r in range(ROWS) for c in range(COLS) if g.data[(ROWS - 1 - r) * COLS + c] != classes[r * COLS + c])
        check(off == 0, "semantic: every cell equals `semgrid predict` (%d differ)" % off)
        img = rospy.wait_for_message(prefix + "/semantic_image", Image, timeout=timeout)
        check(img.header.frame_id in wanted, "semantic_image: frame id %r" % img.header.frame_id)
        check((img.width, img.height, img.encoding, img.step) == (COLS, ROWS, "rgb8", 3 * COLS),
              "semantic_image: rgb8, 1001 x 501 (%d x %d %s, step %d)" % (img.width, img.height, img.encoding, img.step))
        want = b"".join(bytes(COLOURS[c]) for c in classes)
        off = sum(1 for k in range(ROWS * COLS) if img.data[3 * k:3 * k + 3] != want[3 * k:3 * k + 3])
        check(off == 0, "semantic_image: every pixel in its class's colour, row 0 at +y (%d differ)" % off)
    failed = results.count(False)
    print("ros: %d passed, %d failed" % (len(results) - failed, failed))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
