# Parked vehicles facing both ways and at several angles, on sloped ground, with shelters beside
# them: the crossing's roads, traffic and LiDARs, and a site that does not hand the pipeline the
# parked vehicles' heading (issue 16: heading of vehicles that never move, static structure).
# - Parking lane on the south side of the east arm (y = -5.3) with cars nose to nose and tail to
#   tail, a van and a truck; a second lane on the north side of the west arm facing both ways.
# - An angled lot on the NW corner (45 and 135 degrees) and a perpendicular row on the SE corner.
# - Three bus shelters, one beside the parking lane (a car-sized static structure next to cars).
# - Ground rising 2 % to the east and 1 % to the north (0.8 m over the 40 m range in x).
# - Bays are taken in 3 recordings (seeds) of 4, each time parked a little differently (up to
#   0.3 m and 3 degrees): the shelters are the same in every recording, the parked vehicles not.
# Load it by path: rsu simulate --scenario config/scenarios/parked_both_ways.yaml ...
name: parked_both_ways
description: the crossing with parked vehicles facing both ways and angled, shelters beside them, sloped ground
site_frame: site
start_stamp_ns: 1700000000000000000
warmup_s: 60
sweep_motion: true
ground: {z0_m: 0.0, slope_x: 0.02, slope_y: 0.01}

statics:
  - building: {center_m: [36, 36], size_m: [42, 42, 14]}
  - building: {center_m: [-40, 40], size_m: [50, 30, 20]}
  - building: {center_m: [38, -44], size_m: [46, 42, 9]}
  - wall: {from_m: [-14, -12], to_m: [-60, -12], height_m: 1.8}
  - wall: {from_m: [-12, -14], to_m: [-12, -60], height_m: 1.8}
  - building: {center_m: [-48, -48], size_m: [40, 40, 12]}
  # Shelters: the west arm's bus stop, one in the east parking lane, one on the south arm.
  - shelter: {center_m: [-32, 10.2], yaw_deg: 180, length_m: 4.5}
  - shelter: {center_m: [44, -8.6], yaw_deg: 0, length_m: 5.0}
  - shelter: {center_m: [-9.8, -34], yaw_deg: 90, length_m: 4.0}
  - pole: {xy_m: [-6.5, -6.5], height_m: 5.5, arm_m: 5.0, arm_yaw_deg: 90}
  - pole: {xy_m: [6.5, 6.5], height_m: 5.5, arm_m: 5.0, arm_yaw_deg: -90}
  - pole: {xy_m: [-6.5, 6.5], height_m: 5.5, arm_m: 5.0, arm_yaw_deg: 0}
  - pole: {xy_m: [6.5, -6.5], height_m: 5.5, arm_m: 5.0, arm_yaw_deg: 180}
  - pole: {xy_m: [9.0, 9.0], height_m: 6.2, radius_m: 0.15}
  - pole: {xy_m: [-9.0, -9.0], height_m: 5.7, radius_m: 0.15}
  - pole: {xy_m: [-30, -6], height_m: 8}
  - pole: {xy_m: [30, 6], height_m: 8}
  - tree: {xy_m: [20, -9], height_m: 7, crown_m: 4}
  - tree: {xy_m: [-10.3, -25], height_m: 7, crown_m: 3}
  # East arm parking lane (y = -5.3): both directions, bumper to bumper.
  - parked: {class: car, center_m: [18, -5.3], yaw_deg: 0, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: car, center_m: [23.5, -5.3], yaw_deg: 180, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: van, center_m: [29.5, -5.4], yaw_deg: 180, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: car, center_m: [35.5, -5.3], yaw_deg: 0, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: truck, center_m: [53, -5.6], yaw_deg: 180, occupancy: 0.75, jitter_m: 0.3}
  # West arm, north side (y = 5.3): both directions.
  - parked: {class: car, center_m: [-20, 5.3], yaw_deg: 180, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: car, center_m: [-25.5, 5.3], yaw_deg: 0, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: car, center_m: [-40, 5.3], yaw_deg: 0, occupancy: 0.75, jitter_m: 0.3}
  # NW lot: angled bays.
  - parked: {class: car, center_m: [-18, 14], yaw_deg: 45, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: car, center_m: [-21.5, 14], yaw_deg: 45, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: van, center_m: [-25, 14.2], yaw_deg: 225, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: car, center_m: [-28.5, 14], yaw_deg: 135, occupancy: 0.75, jitter_m: 0.3}
  # SE corner: a perpendicular row, noses in and out.
  - parked: {class: car, center_m: [16, -14], yaw_deg: 90, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: car, center_m: [18.6, -14], yaw_deg: -90, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: car, center_m: [21.2, -14], yaw_deg: 90, occupancy: 0.75, jitter_m: 0.3}
  - parked: {class: car, center_m: [-5.3, 28], yaw_deg: -90, occupancy: 0.75, jitter_m: 0.3}

signals:
  - {name: ew, cycle_s: 40, green_s: 16, amber_s: 3, offset_s: 0}
  - {name: ns, cycle_s: 40, green_s: 16, amber_s: 3, offset_s: 20}

lanes:
  # Through traffic. Stop lines 12 m before the centre.
  - {name: eb, points_m: [[-110, -1.75], [110, -1.75]], speed_mps: 13.9, stop_at_m: 98, signal: ew,
     spawn_per_min: 5, mix: [{class: car, weight: 70}, {class: van, weight: 15}, {class: truck, weight: 8}, {class: cyclist, weight: 4}]}
  - {name: wb, points_m: [[110, 1.75], [-110, 1.75]], speed_mps: 13.9, stop_at_m: 98, signal: ew,
     spawn_per_min: 5, mix: [{class: car, weight: 70}, {class: van, weight: 15}, {class: bus, weight: 6}, {class: cyclist, weight: 4}]}
  - {name: nb, points_m: [[1.75, -110], [1.75, 110]], speed_mps: 11.1, stop_at_m: 98, signal: ns,
     spawn_per_min: 4, mix: [{class: car, weight: 75}, {class: van, weight: 15}, {class: truck, weight: 5}, {class: cyclist, weight: 5}]}
  - {name: sb, points_m: [[-1.75, 110], [-1.75, -110]], speed_mps: 11.1, stop_at_m: 98, signal: ns,
     spawn_per_min: 4, mix: [{class: car, weight: 75}, {class: van, weight: 15}, {class: semi, weight: 5}, {class: cyclist, weight: 5}]}
  # Turns.
  - {name: eb_right, points_m: [[-110, -1.75], [-1.75, -1.75], [-1.75, -110]], turn_radius_m: 9, speed_mps: 13.9,
     stop_at_m: 98, signal: ew, spawn_per_min: 1.5, mix: [{class: car, weight: 80}, {class: van, weight: 20}]}
  - {name: wb_left, points_m: [[110, 1.75], [-1.75, 1.75], [-1.75, -110]], turn_radius_m: 12, speed_mps: 13.9,
     stop_at_m: 98, signal: ew, spawn_per_min: 1.2, mix: [{class: car, weight: 85}, {class: truck, weight: 15}]}
  - {name: nb_left, points_m: [[1.75, -110], [1.75, 1.75], [-110, 1.75]], turn_radius_m: 12, speed_mps: 11.1,
     stop_at_m: 98, signal: ns, spawn_per_min: 1.2, mix: [{class: car, weight: 100}]}
  - {name: sb_right, points_m: [[-1.75, 110], [-1.75, 1.75], [-110, 1.75]], turn_radius_m: 9, speed_mps: 11.1,
     stop_at_m: 98, signal: ns, spawn_per_min: 1.5, mix: [{class: car, weight: 80}, {class: van, weight: 20}]}
  # Pedestrians: along a sidewalk, across an arm on the crosswalk (signalled with the parallel road).
  - {name: ped_west_crossing, points_m: [[-70, -8.5], [-10, -8.5], [-10, 8.5], [-70, 8.5]], turn_radius_m: 0.8,
     speed_mps: 1.4, stop_at_m: 64.5, signal: ns, spawn_per_min: 3, mix: [{class: pedestrian, weight: 1}]}
  - {name: ped_north_crossing, points_m: [[8.5, 70], [8.5, 10], [-8.5, 10], [-8.5, 70]], turn_radius_m: 0.8,
     speed_mps: 1.4, stop_at_m: 64.5, signal: ew, spawn_per_min: 2, mix: [{class: pedestrian, weight: 1}]}
  - {name: ped_south_sidewalk, points_m: [[-8.0, -70], [-8.0, -8.0], [-70, -8.0]], turn_radius_m: 0.8,
     speed_mps: 1.3, spawn_per_min: 2, mix: [{class: pedestrian, weight: 1}]}
  - {name: ped_east_sidewalk, points_m: [[70, 8.0], [8.0, 8.0], [8.0, 70]], turn_radius_m: 0.8,
     speed_mps: 1.3, spawn_per_min: 2, mix: [{class: pedestrian, weight: 1}]}

sensors:
  - {name: lidar_ne, model: os1-64-1024, xyz_m: [9.0, 9.0, 6.5], rpy_deg: [0, 12, -135],
     topic: /rsu/lidar_ne/points, frame_id: lidar_ne}
  - {name: lidar_sw, model: os1-64-1024, xyz_m: [-9.0, -9.0, 6.0], rpy_deg: [0, 12, 45],
     topic: /rsu/lidar_sw/points, frame_id: lidar_sw}
