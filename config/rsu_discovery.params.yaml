# Params of rsu_discovery: sync of the sensor topics, then object discovery (ground, multi-scale clustering, L-shape boxes, filters, scores).
# The values are the defaults of the best method (`rsu label --method refined`); a file may give
# only some keys. Schema: config/rsu_discovery.params.schema.json. Every key is documented in the
# params struct named there (nodes/rsu_pipeline/src/params.rs and the stages of rsu_perception).
#   rsu_discovery --ros-args --params-file config/rsu_discovery.params.yaml
#   rsu label --bag BAG --out DIR --params-file config/rsu_discovery.params.yaml
/**:
  ros__parameters:
    detections_topic: /rsu/detections  # Output topic of the same boxes as vision_msgs/Detection3DArray, absolute
    detector:  # The detector of `source: detector` (unused otherwise)
      box_margin_m: 0.3  # A non-ground point belongs to a box within this of it, metres
      checkpoint: ""  # Checkpoint directory (rsu train --out, a self-training round's checkpoint/); needed with source: detector
      fuse_score: true  # Score each object by the geometric mean of the detector's and discovery's score of it
      min_points: 5  # Boxes with fewer points are dropped
      refit: true  # Replace a box by discovery's L-shape fit of its points where that fit passes the dimension filter
      score_threshold: 0.3  # Boxes scored lower are dropped (calibrated score where the checkpoint has one)
    discovered_topic: /rsu/discovered  # Output topic of the discovered objects (rsu_msgs/DiscoveredObjectArray), absolute
    discovery:  # The discovery stages
      articulation:  # Cutting tractor-trailers into their rigid parts
        bin_m: 0.25  # Height-profile bin along the length, metres
        hole_m: 0.5  # Empty bins within this of a measured one are sampling holes, not valleys (they take the...
        min_dip_m: 0.8  # The valley is at least this much lower than the highest point on each side, metres
        min_length_m: 14.0  # Boxes at most this long are never split, metres (longer than any rigid bus or trailer)
        min_part_m: 2.0  # Each part is at least this long, metres (a tractor unit is about 5 m)
      clusterer: multi_scale  # The clustering scheme
      completion:  # Partly seen vehicles grown to a car's size where the ground says something stands there (multi-scale, last scale)
        edge_margin_m: 0.3  # Ground returns within this of the grown box's outline or of the visible box do not count, metres
        enabled: true  # Complete partly seen vehicles (false: a box too small for the filter is rejected)
        evidence_radius_m: 6.0  # Radius around the box within which the ground's return density is measured, metres
        length_m: 4.6  # Length a partial box is grown to, metres (nuScenes' mean car is 4.63 m long)
        max_ground_share: 0.25  # The grown part is occupied when it holds at most this share of the ground returns predicted for it
        min_expected_ground: 4.0  # Fewer predicted ground returns in the grown part than this: no evidence, not completed
        min_points: 15  # Fewest points of a completed cluster
        min_visible_m: 1.2  # The longer visible side is at least this long, metres (pedestrians and posts are shorter)
        min_visible_width_m: 1.0  # The shorter visible side is at least this long, metres (a vehicle's roof faces the pole; a wall's top is narrower)
        width_m: 1.9  # Width a partial box is grown to, metres (nuScenes' mean car is 1.95 m wide)
      filter:  # Vehicle size and point-count bounds
        max_height_m: 4.6  # Largest height above the local ground, metres
        max_length_m: 19.0  # Largest length, metres
        max_points: 200000  # Most points in the cluster
        max_width_m: 3.0  # Largest width, metres
        min_height_m: 1.0  # Smallest height above the local ground, metres
        min_length_m: 2.5  # Smallest length, metres
        min_points: 10  # Fewest points in the cluster
        min_width_m: 1.2  # Smallest width, metres
      # flow: absent, so scene flow is off (a `flow:` mapping with the keys of the schema turns it on)
      ground:  # Ground model parameters
        alpha_down: 0.5  # Weight of an observation below the current estimate (fast descent), 0..1
        alpha_up: 0.02  # Weight of a flat observation above the current estimate (slow rise), 0..1
        cell_m: 1.0  # Side of a BEV cell, metres
        flat_spread_m: 0.25  # A cell observation counts as flat when the 90th minus the 10th z percentile is below th...
        ground_tolerance_m: 0.2  # A point is ground when it lies less than this above the learned surface, metres
        half_extent_m: 80.0  # Half side of the square region the grid covers around the site origin, metres
        island_neighbours: 8  # Islands: a cell with fewer other observed cells within smooth_radius_cells is judged against its nearest ones; no vehicle stands on an island; 0: none
        island_search_m: 30.0  # How far the island test looks for a cell's nearest observed cells, metres
        low_quantile: 0.05  # Per-frame observation of a cell: this quantile of its points' z (0..1)
        max_slope: 0.08  # Largest road slope the smoothness check tolerates (rise over run)
        min_cell_points: 3  # Fewest points in a cell for an observation
        min_frames: 10  # Frames before the learned model replaces the per-frame fallback
        smooth_radius_cells: 4  # Neighbourhood radius of the smoothness check, cells
        smooth_step_m: 0.2  # A cell higher than its neighbourhood's lower quartile by more than this plus `max_slop...
        smooth_wide_radius_cells: 15  # Radius of the wide smoothness check, cells (0: none): a cell is also judged against thi...
        surface_every_frames: 10  # Once learned, the classification surface is rebuilt from the running heights every this...
      lshape:  # Box fitting
        angle_step_rad: 0.017453292519943295  # Heading search step, radians (> 0, at most pi/2); the default is 1 degree
        bev_dedup_m: 0.02  # BEV points closer than this grid (metres) count once in the heading search (0: every po...
        criterion: closeness  # Which criterion scores a heading
      max_object_height_m: 4.8  # Points higher than this above the learned ground are ignored (tree crowns, facades), me...
      multi_scale:  # Multi-scale clustering parameters
        eps_m: 1.0  # DBSCAN radius on the scaled cloud, metres (effective radius at scale `s`: `eps_m / s`)
        min_points: 5  # Minimum neighbourhood size for a core point (the point itself included), at every scale
        scales: [2.0, 1.0, 0.5]  # Scales in the order they are run, large to small (each finite and > 0)
      open_footprint:  # Boxes under which the rays reach the ground where a body would stop them are not vehicles' (multi-scale)
        clearance_m: 0.6  # Largest under-body clearance of the vehicles checked, metres (rays below it reach the ground near the edges)
        edge_margin_m: 0.3  # Ground returns within this of the box's outline do not count, metres
        enabled: true  # Reject boxes under which the ground is seen (false: no check)
        evidence_radius_m: 6.0  # Radius around the box within which the ground's return density is measured, metres
        max_ground_share: 0.75  # Rejected above this share of the returns predicted deeper under it than the clearance allows (open ground: about 1)
        max_length_m: 7.0  # Boxes longer than this are not checked (high-floored trucks and trailers), metres
        min_expected_ground: 10.0  # Fewer returns predicted there than this: no evidence, kept
      roi_range_m: 60.0  # Region of interest: BEV distance from the site origin, metres
      single_scale:  # Single-scale DBSCAN parameters (baselines)
        eps_m: 0.7  # Neighbourhood radius on the original coordinates at scale 1, metres (inclusive: `d <= e...
        min_points: 5  # Minimum neighbourhood size (the point itself included) for a core point, as scikit-lear...
      solidity:  # The solidity check (rays must not pass under an object's own surface)
        cell_m: 0.4  # Map cell side, metres
        margin_m: 0.4  # How far below a cell's lowest point a ray must pass to count as running under it, metres
        max_march_m: 3.0  # BEV distance marched towards the sensor at most, metres
        max_see_through_share: 0.2  # Objects whose see-through share exceeds this are discarded (1 disables the check)
        skip_m: 0.3  # BEV distance from the point skipped before marching (its own surface), metres
      site_memory:  # What a site memory of earlier recordings takes for permanent structure (where one is loaded)
        match_m: 1.0  # Two boxes are at one place when their BEV centres are at most this far apart, metres
        max_centre_spread_m: 0.1  # A structure's box centre lies within this of its mean in every recording, metres
        max_size_spread_m: 0.4  # A structure's length and width lie within this of their means, metres
        max_yaw_spread_deg: 2.0  # A structure's heading (modulo pi) lies within this of its mean, degrees
        min_frames: 50  # A recording votes only when it has at least this many frames
        min_recordings: 3  # Nothing is filtered before the memory holds this many recordings
        persistence: 0.75  # A landmark is structure when static in at least this share of the recordings (and rigid)
        present_share: 0.6  # An object is static in a recording when found at one place in this share of its frames
      window_frames: 1  # Frames aggregated: the current one plus `window_frames - 1` earlier ones
    end_topic: /rsu/discovered/end  # Topic the end of this node's output is announced on (rsu_msgs/StreamEnd), absolute
    end_wait_ms: 3000.0  # After the input's end, and after each cloud still coming in, how long to wait for counted clouds still missing, ms
    fixed_frame: ""  # The fixed (site) frame the objects are given in; empty: the root of the /tf_static tree
    ground_model_file: ""  # Ground model file: loaded at start if present, written back at stop; empty: none
    ground_warmup_frames: 30  # Frames the ground model learns from before discovery starts (skipped with a loaded model)
    max_frame_age_ms: 1000.0  # A waiting frame older than the newest by more than this is dropped (counted), ms; 0: never
    max_sync_gap_ms: 50.0  # Largest stamp difference between the sensors of one synchronized frame, milliseconds, i...
    queue_depth_frames: 8  # Frames waiting for discovery at most; when full the oldest is dropped (counted)
    source: discovery  # discovery (clustering; no training) or detector (a checkpoint's boxes with their points)
    sensor_qos: best_effort  # best_effort (any LiDAR driver) or reliable (a replay that must not lose a cloud)
    sensor_topics: ["/ouster/points"]  # Sensor topics (sensor_msgs/PointCloud2), absolute names; one synchronized frame holds o...
    sensors_end_topic: /rsu/play/end  # Topic of the input's end (rsu_msgs/StreamEnd, latched), absolute
    site_file: ""  # Site description whose sensor poses override /tf_static; empty: /tf_static only
    site_memory_file: ""  # Site memory file: loaded at start if present (its structure is dropped), written back at stop; empty: none
    tf_static_topic: /tf_static  # The static transforms topic (tf2_msgs/TFMessage, latched), absolute
