# Standard metadata for higher-level stamped data types.

# Time the data refers to.
builtin_interfaces/Time stamp

# Coordinate frame the data is associated with.
string frame_id
