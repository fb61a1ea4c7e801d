#!/usr/bin/env python3
"""Bridge icaps' UDP JSON poses (`icaps track --sink udp:HOST:PORT`) into ROS 2.

Runs on the ROS 2 machine (any RMW: Fast DDS, Cyclone DDS, rmw_zenoh), needs only rclpy and
geometry_msgs. Each datagram is one frame (see src/sink/udp.rs); each object becomes a
geometry_msgs/msg/PoseStamped on /icaps/<category>_<track_id>/pose, the same topics the
`zenoh` sink publishes natively, with header.frame_id the camera's optical frame and
header.stamp the ROS time the datagram arrived (the JSON timestamp_s counts from the stream
start, not the epoch).

    python3 scripts/udp_to_ros2.py --port 9870 --frame-id camera_depth_optical_frame
"""
import argparse
import json
import socket

import rclpy
from geometry_msgs.msg import PoseStamped


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bind", default="0.0.0.0")
    ap.add_argument("--port", type=int, default=9870)
    ap.add_argument("--frame-id", default="camera_depth_optical_frame")
    args = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("icaps_udp_bridge")
    publishers = {}
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((args.bind, args.port))
    sock.settimeout(0.5)  # wake up to notice Ctrl-C / shutdown
    while rclpy.ok():
        try:
            frame = json.loads(sock.recv(65535))
        except socket.timeout:
            continue
        stamp = node.get_clock().now().to_msg()
        for o in frame["objects"]:
            topic = f"/icaps/{o['category']}_{o['track_id']}/pose"
            if topic not in publishers:
                publishers[topic] = node.create_publisher(PoseStamped, topic, 10)
            msg = PoseStamped()
            msg.header.stamp = stamp
            msg.header.frame_id = args.frame_id
            p, q = msg.pose.position, msg.pose.orientation
            p.x, p.y, p.z = (float(v) for v in o["translation_m"])
            q.x, q.y, q.z, q.w = (float(v) for v in o["rotation_xyzw"])
            publishers[topic].publish(msg)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
