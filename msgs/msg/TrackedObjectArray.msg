# Every tracked vehicle of one synchronized frame.
# header.stamp is the synchronized frame's stamp; header.frame_id is the site (fixed) frame.
std_msgs/Header header

# The objects, sorted by track_id.
TrackedObject[] objects
