"""Decodes every message of an MCAP file with the official `mcap` reader and `mcap-ros2-support`,
through the schemas embedded in the file (ros2msg), the way Foxglove and other ROS-free tools
read a bag. Prints one JSON object: per topic the message count, the schema name and, for
PointCloud2, the frame ids, total points and field names; for TFMessage the (parent, child) pairs.

usage: check_mcap_ros2.py FILE.mcap
"""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main():
    topics = {}
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            t = topics.setdefault(channel.topic, {"count": 0, "schema": schema.name,
                                                  "encoding": schema.encoding})
            t["count"] += 1
            if schema.name == "sensor_msgs/msg/PointCloud2":
                t.setdefault("frame_ids", [])
                if msg.header.frame_id not in t["frame_ids"]:
                    t["frame_ids"].append(msg.header.frame_id)
                t["points"] = t.get("points", 0) + msg.width * msg.height
                t["fields"] = [fl.name for fl in msg.fields]
                if len(msg.data) != msg.row_step * msg.height:
                    raise SystemExit(f"{channel.topic}: data {len(msg.data)} != row_step x height")
            elif schema.name == "tf2_msgs/msg/TFMessage":
                t["transforms"] = [[tr.header.frame_id, tr.child_frame_id] for tr in msg.transforms]
    print(json.dumps(topics))


if __name__ == "__main__":
    main()
