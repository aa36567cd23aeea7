"""Files and wire formats in and out: Terrex HDF5 map and run files (self-contained, checked
against the cell budget), .npy and JSON input, the one atomic writer, robot profile files, the
importers (chosen by content), ROS bags and ROS-shaped outputs.

Built on the core package; no torch.
"""
