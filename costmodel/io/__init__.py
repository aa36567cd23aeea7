"""Files and wire formats in and out: Terrex HDF5 map and run files (self-contained, checked
against the cell budget), .npy and JSON input, the one atomic writer, robot profile files and the
importers (chosen by content; grid_map messages are read by ``costmodel.ros.gridmap``). ROS
bags and ROS-shaped outputs are ``costmodel.ros``'s.

Built on the core package; one layer with ``costmodel.ros`` (the importer reads grid_map sources
through it, ros bins clouds with io's binning); no torch.
"""
