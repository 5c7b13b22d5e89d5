# Case 1 (landing at a pre-defined location) flown with the real stereo chain.
#
# The terrain, flight and target of land_target.yaml, but the map is built from rendered
# images through tracker -> range-VIO -> keyframe bundle adjustment -> semi-global
# matching, with the camera, IMU and LRF on a rotorcraft body that follows the vehicle.
# The vehicle starts in a 1 s hover at the first waypoint (the VIO levels itself from
# gravity), flies to the target, finds it unseen, surveys it with a lawnmower at 4 m and
# lands at the best site.
# Expected: case "target", touchdown inside the target circle on truly safe ground.
name: land_target_stereo
terrain:
  size: [30.0, 20.0]
  resolution: 0.02
  undulation: {amplitude: 0.1, wavelength: 12.0, octaves: 2}
  rocks: {density: 0.05, sfd: {d_min: 0.12, d_max: 0.4, exponent: 2.5}}
  seed: 3
flight:
  waypoints: [[3.0, 10.0, 5.0], [12.0, 10.0, 5.0]]
  frame_rate: 5.0
  hover_s: 1.0
depth: stereo
camera: {width: 320, height: 240, hfov_deg: 100}
map: {layers: 3, resolution: 0.06, size: 256}
detector: {safety_radius: 0.7, keep_out_radius: 0.5, slope_max_deg: 10,
           rock_radius: 0.25, roughness_max: 0.05}
vehicle: {max_speed: 2.0, max_accel: 1.0, battery_wh: 40.0, reserve_fraction: 0.2}
landing: {x: 24.0, y: 10.0, radius: 2.5, survey_height: 4.0, overlap: 0.3,
          fallback_radius: 25.0, reevaluate_distance: 3.0, cruise_height: 5.0}
seed: 1
