# Hover with no motion for 60 s at 10 m above a rough patch (the case that breaks plain
# VIO: no parallax, no acceleration). Scale and position are held by the LRF range facets.
# Expected (perception.json): position error of a few centimetres at the end, roll and
# pitch error <= 2°, no stereo pairs (no baseline), health nominal after initialisation.
name: vio_hover
terrain:
  size: [40.0, 40.0]
  resolution: 0.05
  undulation: {amplitude: 0.3, wavelength: 8.0, octaves: 3}
  rocks: {density: 0.05, sfd: {d_min: 0.2, d_max: 0.8, exponent: 2.0}}
  seed: 5
flight:
  waypoints: [[20.0, 20.0, 10.0]]
  hover_s: 60.0
  frame_rate: 10.0
depth: stereo
map: {layers: 3, resolution: 0.1, size: 256}
detector: {safety_radius: 1.0, keep_out_radius: 0.7, slope_max_deg: 15,
           rock_radius: 0.35, roughness_max: 0.15}
seed: 6
