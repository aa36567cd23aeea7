"""ROS bags in and out, read and written with rosbags (no ROS installation needed).

* :func:`import_bag` — a robot's runs (trajectory, commands, attitude, map) from a ROS 1 or
  ROS 2 bag (:mod:`costmodel.ros.bags.experience`);
* :func:`list_topics` — a bag's topics, types and message counts;
* :mod:`costmodel.ros.bags.writer` — bags of Terrex's outputs (map, costmap, path) and of run
  files.
"""

from costmodel.ros.bags.experience import import_bag
from costmodel.ros.bags.reader import Topic, list_topics
from costmodel.ros.bags.runs import BagImport

__all__ = ["BagImport", "Topic", "import_bag", "list_topics"]
