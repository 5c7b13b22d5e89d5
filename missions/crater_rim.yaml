# Crater rim at 20 m with 10 cm cells, as the paper's Figure 8 (Victoria-like crater).
#
# An 80 m x 60 m terrain: a flat-floored crater of 30 m radius, 8 m deep, with a steep wall
# (35°) and a raised rim, plus gentle undulation and sparse rocks. The vehicle flies across
# the rim at 20 m above ground (terrain following). Map: 3 layers, 10 cm finest cells.
# Detector as Figure 8: safety radius 1.0 m, slope threshold 20°.
# Expected: landing sites on the flat terrain outside the crater and on the floor, none on
# the wall below the rim, which violates the slope constraint.
name: crater_rim
terrain:
  size: [80.0, 60.0]
  resolution: 0.05
  origin: [0.0, 0.0]
  undulation: {amplitude: 0.15, wavelength: 12.0, octaves: 2}
  craters:
    - {x: 70.0, y: 30.0, radius: 30.0, depth: 8.0, rim_height: 1.5, rim_width: 4.0, wall_deg: 35.0}
  rocks: {density: 0.02, diameter: 0.5}
  seed: 3
flight:
  waypoints: [[15.0, 30.0, 20.0], [60.0, 30.0, 20.0]]
  speed: 2.0
  frame_rate: 1.0
depth: simulated
map: {layers: 3, resolution: 0.1, size: 512}
detector: {safety_radius: 1.0, keep_out_radius: 0.7, slope_max_deg: 20,
           rock_radius: 0.35, roughness_max: 0.15}
seed: 2
