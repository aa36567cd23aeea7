"""ROS message shapes in and out, and nothing else (as grid_map_ros is to grid_map_core):
``grid_map_msgs/GridMap`` messages to Terrex maps (:mod:`costmodel.ros.gridmap`), Terrex's maps,
costmaps and paths as ROS messages (:mod:`costmodel.ros.outputs`), and ROS 1 / ROS 2 / MCAP bags
read and written with rosbags (:mod:`costmodel.ros.bags`; no ROS installation needed).

One layer with ``io``: built on ``core`` and on io's binning and bounded decompression, and
read by io's map importer (``costmodel.io.importers.import_map`` takes grid_map bags and
rosbridge JSON); no torch.
"""
