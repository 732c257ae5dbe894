# How many of a discovered object's points came from one window frame of one LiDAR.

# Age of the window frame: 0 = the current frame, 1 = the frame before it, ...
uint8 frame_age

# Index of the LiDAR in the site's sensor list (sensor topics sorted by name).
uint8 sensor

# Points of the object from that frame and LiDAR.
uint32 num_points
