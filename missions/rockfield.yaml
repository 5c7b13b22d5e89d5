# Rock field at 5-6 m, as the paper's Figure 10 (the demo mission).
#
# A 30 m x 30 m terrain on a 5° plane with half-sphere rocks (height = diameter / 2) drawn
# from a power-law size-frequency distribution between 12 cm and 60 cm, 0.15 rocks/m². The
# vehicle crosses it east-west and back at 5.5 m above ground, 1 m/s, 2 frames/s. Depth is
# simulated: every pixel ray-cast, perturbed by a 0.25 px disparity error for a 4.8 m
# baseline. Map: 3 layers, 6 cm finest cells, 512 x 512. Detector: safety radius 0.7 m,
# keep-out 0.5 m, slope 10°, rock area 0.25 m, roughness 5 cm.
# Expected: every rock taller than 5 cm inside the swath is red with a margin, the flat
# ground between rocks green, and several landing sites listed in sites.json.
name: rockfield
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
  frame_rate: 2.0
depth: simulated
camera: {width: 640, height: 480, hfov_deg: 100}
stereo_noise: {disparity_sigma_px: 0.25, baseline: 4.8}
map: {layers: 3, resolution: 0.06, size: 512}
detector: {safety_radius: 0.7, keep_out_radius: 0.5, slope_max_deg: 10,
           rock_radius: 0.25, roughness_max: 0.05}
seed: 1
