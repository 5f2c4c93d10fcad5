"""A ROS 2 image subscriber for `nighthawk bench record`, as rmw_zenoh's would be: a Zenoh client on
the bridge's endpoint taking every sensor_msgs/msg/Image sample of /nighthawk/camera/image_raw, so
the bridge really serialises and sends each 640x480 frame. Runs until killed."""

import sys
import time
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "ros2"))
import ros2_wire as wire  # noqa: E402


def main(port: int) -> None:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["tcp/127.0.0.1:{port}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    image = "sensor_msgs/msg/Image"
    key = wire.data_key(0, "/nighthawk/camera/image_raw", wire.dds_type_name(image), wire.rihs01(image))
    deadline = time.monotonic() + 30
    while True:
        try:
            session = zenoh.open(conf)
            break
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    received = [0]
    session.declare_subscriber(key, lambda sample: received.__setitem__(0, received[0] + 1))
    while True:
        time.sleep(1)


if __name__ == "__main__":
    main(int(sys.argv[1]))
