# Dense queues of heavy vehicles (issue 16, queues of buses, trucks and tractor-trailers): a 3-lane
# westbound approach whose red lasts long enough for buses, rigid trucks and semis to queue 1.5 m
# apart, bumper to bumper, in the lanes beside each other, watched by a single Ouster from the
# stop line's corner. The nearer lanes and the eastbound traffic that passes in front of the
# sensor hide most of every farther vehicle; the far ones are seen as roofs and one side only.
# - Westbound lanes at y = 1.75, 5.25, 8.75 (stop line at x = 15); two eastbound lanes; a side road.
# - Ground rising 4 % to the east (2.4 m over the 60 m of queue), 1 % to the north.
# - A bus shelter beside the outer lane, a wall behind it, trees and sign gantries.
# Load it by path: rsu simulate --scenario config/scenarios/truck_queue.yaml ...
name: truck_queue
description: 3 queued westbound lanes of buses, trucks and semis 1.5 m apart, one OS1-64, 4 % ramp
site_frame: site
start_stamp_ns: 1700000000000000000
warmup_s: 75
sweep_motion: true
ground: {z0_m: 0.0, slope_x: 0.04, slope_y: 0.01}

statics:
  - building: {center_m: [45, 40], size_m: [50, 30, 18]}
  - building: {center_m: [-40, 40], size_m: [40, 30, 12]}
  - building: {center_m: [45, -40], size_m: [50, 40, 10]}
  - building: {center_m: [-40, -40], size_m: [40, 40, 15]}
  - shelter: {center_m: [40, 12.6], yaw_deg: 180, length_m: 6.0}
  - wall: {from_m: [14, 15], to_m: [75, 15], height_m: 1.2}
  - pole: {xy_m: [13, -11], height_m: 5.5, arm_m: 9.0, arm_yaw_deg: 90}
  - pole: {xy_m: [-13, 11], height_m: 5.5, arm_m: 9.0, arm_yaw_deg: -90}
  - pole: {xy_m: [30, -9], height_m: 9}
  - pole: {xy_m: [60, -9], height_m: 9}
  - pole: {xy_m: [25, 13], height_m: 8}
  - tree: {xy_m: [55, 13], height_m: 8, crown_m: 5}
  - tree: {xy_m: [20, -12], height_m: 7, crown_m: 4}
  - tree: {xy_m: [-25, 13], height_m: 7, crown_m: 4}

signals:
  - {name: ew, cycle_s: 60, green_s: 12, amber_s: 3, offset_s: 0}
  - {name: ns, cycle_s: 60, green_s: 40, amber_s: 3, offset_s: 45}

lanes:
  # Westbound approach: 3 lanes, heavy vehicles outside. Lanes start at x = 150: stop line at 135 m.
  - {name: wb_outer, points_m: [[150, 8.75], [-120, 8.75]], speed_mps: 11.1, stop_at_m: 135, signal: ew,
     spawn_per_min: 10, standstill_gap_m: 1.5,
     mix: [{class: bus, weight: 35}, {class: semi, weight: 30}, {class: truck, weight: 20}, {class: car, weight: 15}]}
  - {name: wb_middle, points_m: [[150, 5.25], [-120, 5.25]], speed_mps: 12.5, stop_at_m: 135, signal: ew,
     spawn_per_min: 10, standstill_gap_m: 1.5,
     mix: [{class: semi, weight: 30}, {class: bus, weight: 20}, {class: truck, weight: 20}, {class: car, weight: 20}, {class: van, weight: 10}]}
  - {name: wb_inner, points_m: [[150, 1.75], [-120, 1.75]], speed_mps: 13.9, stop_at_m: 135, signal: ew,
     spawn_per_min: 9, standstill_gap_m: 2.0,
     mix: [{class: car, weight: 50}, {class: van, weight: 20}, {class: truck, weight: 20}, {class: semi, weight: 10}]}
  # Eastbound: passes between the sensor and the queues.
  - {name: eb_inner, points_m: [[-120, -1.75], [150, -1.75]], speed_mps: 13.9, stop_at_m: 105, signal: ew,
     spawn_per_min: 8, mix: [{class: car, weight: 70}, {class: van, weight: 15}, {class: bus, weight: 15}]}
  - {name: eb_outer, points_m: [[-120, -5.25], [150, -5.25]], speed_mps: 12.5, stop_at_m: 105, signal: ew,
     spawn_per_min: 5, mix: [{class: semi, weight: 40}, {class: truck, weight: 30}, {class: car, weight: 30}]}
  # Side road: runs while the approach waits.
  - {name: nb, points_m: [[1.75, -120], [1.75, 120]], speed_mps: 11.1, stop_at_m: 105, signal: ns,
     spawn_per_min: 8, mix: [{class: car, weight: 70}, {class: van, weight: 15}, {class: bus, weight: 15}]}
  - {name: sb, points_m: [[-1.75, 120], [-1.75, -120]], speed_mps: 11.1, stop_at_m: 105, signal: ns,
     spawn_per_min: 8, mix: [{class: car, weight: 70}, {class: truck, weight: 15}, {class: semi, weight: 15}]}

sensors:
  - {name: lidar_se, model: os1-64-1024, xyz_m: [14.0, -9.0, 6.5], rpy_deg: [0, 12, 60],
     topic: /rsu/lidar_se/points, frame_id: lidar_se}
