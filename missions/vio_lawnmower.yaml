# A lawnmower survey at 10 m above ground over a 40 m x 30 m area of a cratered terrain,
# lines 8 m apart, 2 m/s, hovering 1 s at each turn. Camera VGA 100° at 10 frames/s.
# Expected (perception.json): drift <= 0.5 % of the distance flown, roll and pitch error
# <= 2°, a median depth error under 1 % of range; landing sites between the rocks.
name: vio_lawnmower
terrain:
  size: [60.0, 50.0]
  resolution: 0.05
  undulation: {amplitude: 0.3, wavelength: 15.0, octaves: 3}
  craters:
    - {x: 30.0, y: 25.0, radius: 6.0, depth: 1.5, rim_height: 0.4, rim_width: 2.0}
  rocks: {density: 0.05, sfd: {d_min: 0.2, d_max: 0.8, exponent: 2.0}}
  seed: 9
flight:
  pattern: {kind: lawnmower, rect: [10.0, 10.0, 50.0, 40.0], spacing: 8.0, height: 10.0}
  speed: 2.0
  frame_rate: 10.0
  hover_s: 1.0
depth: stereo
map: {layers: 3, resolution: 0.1, size: 512}
detector: {safety_radius: 1.0, keep_out_radius: 0.7, slope_max_deg: 15,
           rock_radius: 0.35, roughness_max: 0.15}
seed: 8
