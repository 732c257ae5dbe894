# One tracked vehicle in one synchronized frame, after tracking and online (causal) refinement.
# Coordinates are in the frame of the enclosing TrackedObjectArray's header (the site frame).
# vision_msgs/Detection3D has no velocity, hence this message (a Detection3DArray is published beside it).

# Track id, stable over the track's life (never reused within one run).
uint32 track_id

# Box: centre pose and full size in metres (size.x = length along the heading, size.y = width, size.z = height).
vision_msgs/BoundingBox3D bbox

# Heading of the length axis, radians counter-clockwise about +z from +x (the exact value of
# bbox.center.orientation's yaw).
float64 yaw

# Velocity in the site frame, m/s.
geometry_msgs/Vector3 velocity

# Confidence in 0..1.
float64 score

# nuScenes attribute: vehicle.moving, vehicle.stopped, vehicle.parked, or empty when unknown.
string attribute

# Points of the object in this frame (0 when not known).
uint32 num_points
