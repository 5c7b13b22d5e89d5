# The demo rock field flown with the real stereo chain (depth: stereo).
#
# Same terrain as rockfield.yaml (30 m x 30 m, 5° plane, power-law rocks 12-60 cm). The
# vehicle hovers 2 s at take-off (VIO initialisation: gravity alignment, scale from the
# LRF), then crosses the field east-west and back at 5.5 m above ground, 1 m/s, hovering
# 2 s at each waypoint. Rendered VGA images (100°), ADIS16448-grade IMU at 200 Hz and a
# downward LRF feed tracker -> range-VIO -> keyframe bundle adjustment -> semi-global
# matching; the range images enter the same map and detector as in simulated mode.
# Expected: the same hazards and landing sites as rockfield.yaml, perception.json with a
# drift well under 0.5 % of the distance flown and a median depth error under 1 % of range.
name: stereo_rockfield
terrain:
  size: [30.0, 30.0]
  resolution: 0.02
  origin: [0.0, 0.0]
  plane: {slope_deg: 5.0, aspect_deg: 30.0}
  rocks:
    density: 0.15
    sfd: {d_min: 0.12, d_max: 0.6, exponent: 2.0}
  seed: 7
flight:
  waypoints: [[2.0, 12.0, 5.5], [28.0, 12.0, 5.5], [28.0, 18.0, 5.5], [2.0, 18.0, 5.5]]
  speed: 1.0
  frame_rate: 5.0
  hover_s: 2.0
depth: stereo
camera: {width: 640, height: 480, hfov_deg: 100}
map: {layers: 3, resolution: 0.06, size: 512}
detector: {safety_radius: 0.7, keep_out_radius: 0.5, slope_max_deg: 10,
           rock_radius: 0.25, roughness_max: 0.05}
pipeline: {detect_period: 2.0}
seed: 1
