#!/usr/bin/env python3
"""Publishes a KITTI .bin scan as sensor_msgs/PointCloud2 (x, y, z, intensity float32) on a
topic, a few times, with a given frame id.

Usage: publish_scan.py SCAN.bin TOPIC FRAME_ID [N] [hostile]

With `hostile`, each round first publishes malformed clouds (frame id `bad`: truncated data,
width * point_step overflowing 32 bits, offsets past point_step, wrong datatypes, a missing
field, the other byte order, point_step 0, row_step too small), then the scan as two rows padded
by row_step (frame id FRAME_ID + `_padded`), then the plain scan: a node must drop every bad
cloud, survive, and publish the good ones."""
import struct
import sys

import rospy
from sensor_msgs.msg import PointCloud2, PointField

NAMES = ["x", "y", "z", "intensity"]


def cloud(frame, data, width, height=1, point_step=16, row_step=None, fields=None, bigendian=False):
    msg = PointCloud2()
    msg.header.frame_id = frame
    msg.height, msg.width = height, width
    msg.fields = fields if fields is not None else [PointField(n, 4 * i, PointField.FLOAT32, 1) for i, n in enumerate(NAMES)]
    msg.is_bigendian, msg.point_step, msg.is_dense = bigendian, point_step, True
    msg.row_step = row_step if row_step is not None else (point_step * width) & 0xFFFFFFFF
    msg.data = data
    return msg


def hostile(data, n):
    f = lambda offs, types=(PointField.FLOAT32,) * 4: [PointField(nm, o, t, 1) for nm, o, t in zip(NAMES, offs, types)]
    return [
        cloud("bad", data[: len(data) // 2], n),  # truncated
        cloud("bad", data[:32], (1 << 28) + 1, row_step=16),  # width * 16 wraps to 16 in 32 bits
        cloud("bad", data, n, fields=f([0, 4, 8, 13])),  # intensity past point_step
        cloud("bad", data, n, fields=f([0, 4, 8, 0xFFFFFFFF])),  # offset + 4 wraps in 32 bits
        cloud("bad", data, n, fields=f([0, 4, 8, 12], (7, 7, 7, PointField.FLOAT64))),  # float64 intensity
        cloud("bad", data, n, fields=f([0, 4, 8])),  # no intensity
        cloud("bad", data, n, bigendian=True),  # other byte order
        cloud("bad", data, n, point_step=0, row_step=0),
        cloud("bad", data, n // 2, height=2, row_step=16 * (n // 2) - 4),  # row_step too small
        cloud("bad", data, 0xFFFFFFFF, height=0xFFFFFFFF, point_step=16, row_step=0xFFFFFFFF),
    ]


def padded(frame, data, n):
    """The scan as two rows with 8 junk bytes after each row's points. An odd count gets one NaN
    point more, which every layer skips, so the layers are the scan's."""
    if n % 2:
        data, n = data + struct.pack("<4f", float("nan"), 0.0, 0.0, 0.0), n + 1
    half = n // 2
    rows = [data[: 16 * half], data[16 * half : 32 * half]]
    junk = struct.pack("<2f", float("nan"), 1e30)
    return cloud(frame, rows[0] + junk + rows[1] + junk, half, height=2, row_step=16 * half + 8)


def main():
    scan, topic, frame = sys.argv[1], sys.argv[2], sys.argv[3]
    repeats = int(sys.argv[4]) if len(sys.argv) > 4 else 3
    evil = len(sys.argv) > 5 and sys.argv[5] == "hostile"
    rospy.init_node("publish_scan", anonymous=True)
    data = open(scan, "rb").read()
    n = len(data) // 16
    good = cloud(frame, data, n)
    pub = rospy.Publisher(topic, PointCloud2, queue_size=20, latch=True)
    rate = rospy.Rate(2)
    for _ in range(repeats):
        if rospy.is_shutdown():
            break
        if evil:
            for msg in hostile(data, n) + [padded(frame + "_padded", data, n)]:
                msg.header.stamp = rospy.Time.now()
                pub.publish(msg)
                rospy.sleep(0.15)
        good.header.stamp = rospy.Time.now()
        pub.publish(good)
        rate.sleep()
    rospy.sleep(1.0)


if __name__ == "__main__":
    main()
