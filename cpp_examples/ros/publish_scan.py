#!/usr/bin/env python3
"""Publishes a KITTI .bin scan as sensor_msgs/PointCloud2 (x, y, z, intensity float32) on a
topic, a few times, with a given frame id. Usage: publish_scan.py SCAN.bin TOPIC FRAME_ID [N]"""
import struct
import sys

import rospy
from sensor_msgs.msg import PointCloud2, PointField


def main():
    scan, topic, frame = sys.argv[1], sys.argv[2], sys.argv[3]
    repeats = int(sys.argv[4]) if len(sys.argv) > 4 else 3
    rospy.init_node("publish_scan", anonymous=True)
    data = open(scan, "rb").read()
    n = len(data) // 16
    msg = PointCloud2()
    msg.header.frame_id = frame
    msg.height, msg.width = 1, n
    msg.fields = [PointField(name, 4 * i, PointField.FLOAT32, 1) for i, name in enumerate(["x", "y", "z", "intensity"])]
    msg.is_bigendian, msg.point_step, msg.row_step, msg.is_dense = False, 16, 16 * n, True
    msg.data = data
    pub = rospy.Publisher(topic, PointCloud2, queue_size=1, latch=True)
    rate = rospy.Rate(2)
    for _ in range(repeats):
        if rospy.is_shutdown():
            break
        msg.header.stamp = rospy.Time.now()
        pub.publish(msg)
        rate.sleep()
    rospy.sleep(1.0)


if __name__ == "__main__":
    main()
