# Range-VIO over a 200 m straight line at 15 m above ground (the paper's xVIO case).
#
# A 240 m x 40 m terrain at 10 cm cells: undulation, two craters and sparse rocks. After a
# 3 s hover at take-off the vehicle flies 200 m east at 4 m/s (constant velocity between
# the acceleration and braking phases: no inertial excitation, scale only from the LRF
# facets) and hovers 3 s at the end. Camera VGA 100° at 10 frames/s.
# Expected (perception.json): position error <= 0.5 % of the distance flown (aim 0.3 %),
# roll and pitch error <= 2° (3 sigma), health nominal after initialisation.
name: vio_line
terrain:
  size: [240.0, 40.0]
  resolution: 0.1
  origin: [0.0, 0.0]
  undulation: {amplitude: 0.6, wavelength: 25.0, octaves: 3}
  craters:
    - {x: 80.0, y: 22.0, radius: 8.0, depth: 2.0, rim_height: 0.5, rim_width: 2.0}
    - {x: 160.0, y: 16.0, radius: 12.0, depth: 3.0, rim_height: 0.8, rim_width: 3.0}
  rocks: {density: 0.01, sfd: {d_min: 0.3, d_max: 1.2, exponent: 2.0}}
  seed: 11
flight:
  waypoints: [[20.0, 20.0, 15.0], [220.0, 20.0, 15.0]]
  speed: 4.0
  frame_rate: 10.0
  hover_s: 3.0
depth: stereo
map: {layers: 3, resolution: 0.1, size: 512}
detector: {safety_radius: 1.0, keep_out_radius: 0.7, slope_max_deg: 15,
           rock_radius: 0.35, roughness_max: 0.15}
seed: 4
