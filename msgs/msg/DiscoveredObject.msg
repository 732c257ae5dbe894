# One object found by unsupervised object discovery (multi-frame, multi-LiDAR aggregation,
# multi-scale clustering, box fitting) in one synchronized frame of a road-side unit.
# Coordinates are in the frame of the enclosing DiscoveredObjectArray's header (the site frame).
# This message is the whole interface between the discovery node and the tracker and recorder
# nodes: it carries everything they read, at the precision discovery computed it.

# Index of the object within its frame; unique within one DiscoveredObjectArray. Not a track id.
uint32 id

# Fitted box: centre pose and full size in metres (size.x = length along the heading, size.y = width,
# size.z = height from the local ground to the highest point; the centre is at mid-height).
vision_msgs/BoundingBox3D bbox

# Confidence in 0..1, used to rank detections (discovery has no classifier of its own).
float64 score

# Frame ids of the LiDARs that saw the object, sorted.
string[] source_sensors

# Number of points in `points`.
uint32 num_points

# Number of aggregated frames (sliding window) the points come from.
uint32 num_frames

# The object's points in the site frame: x, y, z (float32, metres) and, when the capture times are
# known, t (float32, seconds relative to header.stamp; earlier window frames are negative unless
# scene flow moved them onto the current frame). Unordered, height 1, little endian, dense.
sensor_msgs/PointCloud2 points

# Heading of the length axis (bbox.size.x), radians counter-clockwise about +z from +x, in
# (-pi/2, pi/2] (defined modulo pi). bbox.center.orientation holds the same rotation as a
# quaternion for generic consumers; this field is the exact value.
float64 yaw

# The box fit's criterion cost at the chosen heading (lower is better; unit depends on the criterion).
float64 fit_cost

# Number of distinct LiDARs whose points make up the object.
uint32 num_sensors

# Point counts per (window frame age, sensor index), sorted.
PointSource[] sources
