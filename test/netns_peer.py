"""
A stranger's ROS 2 process in the test's network namespace: does it reach gear_controller.

Run by ``test_network_local_node.py`` as ``python netns_peer.py SECONDS``; the environment says
how it discovers (``ROS_STATIC_PEERS``, ``ROS_DOMAIN_ID``). Lists the nodes and tries
``/gear_controller/set_parameters`` (what ``ros2 param set /gear_controller g1 0.25`` does)
until it succeeds or the time is up; prints one JSON line ``{"found": bool, "set": bool|null}``.
"""
import json
import sys
import time

from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.parameter import Parameter


def main():
    timeout = float(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('gear_netns_peer')
    client = node.create_client(SetParameters, '/gear_controller/set_parameters')
    found, result = False, None
    end = time.monotonic() + timeout
    while time.monotonic() < end and result is None:
        rclpy.spin_once(node, timeout_sec=0.2)
        found = found or 'gear_controller' in node.get_node_names()
        if client.service_is_ready():
            request = SetParameters.Request(
                parameters=[Parameter('g1', value=0.25).to_parameter_msg()])
            future = client.call_async(request)
            rclpy.spin_until_future_complete(node, future,
                                             timeout_sec=max(0.5, end - time.monotonic()))
            if future.done():
                result = bool(future.result().results[0].successful)
    print(json.dumps({'found': found, 'set': result}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
