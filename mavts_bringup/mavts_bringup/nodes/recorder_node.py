"""The *recorder* node: every topic of its namespace into a rosbag2 bag (a directory with MCAP storage).

The bag is the one ``ros2 bag record`` writes (:mod:`mavts_bringup.bag`):
``output_path/metadata.yaml`` and ``output_path/<name>_0.mcap``, so ``ros2 bag
info|play``, rosbags and Foxglove open it. Topics are found and subscribed by
:class:`mavts_bringup.bag_ros.TopicRecorder` (raw CDR, a QoS that matches every
publisher, looked for again every ``rescan_period_s`` so late publishers are
recorded too). On SIGINT/SIGTERM the bag is closed (MCAP summary and index,
then ``metadata.yaml``), so it is complete after a Ctrl-C.
"""
from __future__ import annotations

import sys
from pathlib import Path

from mavts_controller.nodes.node_params import ParameterError, ParamSpec, declare_parameters, run_nodes
from rclpy.node import Node

from mavts_bringup.bag import BagError, BagWriter
from mavts_bringup.bag_ros import TopicRecorder

STATS_PERIOD_S = 5.0

PARAMETERS = (
    ParamSpec("output_path", "recording", "path",
              "bag directory to create (it must not exist; its parent must)"),
    ParamSpec("extra_topics", ["/rosout"], "", "absolute topics recorded besides the namespace's"),
    ParamSpec("rescan_period_s", 1.0, "s", "period of the search for new topics", 0.1, 60.0),
)


class RecorderNode(Node):
    """Subscribes to every topic of its namespace (plus ``extra_topics``) and writes the bag."""

    def __init__(self) -> None:
        super().__init__("recorder")
        self._values = declare_parameters(self, PARAMETERS)
        self._path = Path(self._values["output_path"])
        try:
            self._writer = BagWriter(self._path, library="mavts recorder (mcap-python)")
        except BagError as error:
            raise ParameterError(f"parameter 'output_path': {error}") from None
        prefix = self.get_namespace().rstrip("/") + "/"
        extra = {t for t in self._values["extra_topics"] if t}
        self._topics = TopicRecorder(self, self._writer, lambda t: t.startswith(prefix) or t in extra,
                                     self._log_event)
        self.create_timer(self._values["rescan_period_s"], self._topics.scan)
        self.create_timer(STATS_PERIOD_S, self._stats)
        self._topics.scan()
        self.get_logger().info(f"recorder ready: topics under {prefix} -> {self._path}")

    def _log_event(self, text: str) -> None:
        self.get_logger().info(text)

    def _stats(self) -> None:
        counts = self._topics.counts
        self.get_logger().info(f"recorded {sum(counts.values())} messages on {len(counts)} topics")

    def finish(self) -> None:
        """Close the bag: MCAP summary, then metadata.yaml (idempotent)."""
        metadata = self._writer.close()["rosbag2_bagfile_information"]
        self.get_logger().info(f"recording closed: {metadata['message_count']} messages, "
                               f"{len(metadata['topics_with_message_count'])} topics in {self._path}")

    def destroy_node(self) -> None:
        try:
            self.finish()  # however the node stops, the bag gets its summary and metadata
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_nodes([RecorderNode], "recorder", args)


if __name__ == "__main__":
    sys.exit(main())
