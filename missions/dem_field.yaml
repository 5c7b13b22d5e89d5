# An imported DEM: missions/terrains/field.npy, 16 m x 16 m at 5 cm (row = +y, col = +x).
#
# The DEM is a gently undulating 3° slope with rocks of 25-80 cm. Cell [0, 0] is centred at
# world (0, 0). The vehicle flies a lawnmower over the central 12 m x 12 m at 6 m above
# ground, 3 m between lines. Map: 3 layers, 5 cm finest cells, 256 x 256 (12.8 m window).
# Expected: rocks taller than 10 cm (the roughness threshold) red with their margin, most of
# the open ground green, sites in the gaps. Imported DEMs carry no rock list, so this
# mission has no rock ground truth.
name: dem_field
terrain:
  dem: terrains/field.npy
  resolution: 0.05
  origin: [0.0, 0.0]
flight:
  pattern: {kind: lawnmower, rect: [2.0, 2.0, 14.0, 14.0], spacing: 3.0, height: 6.0}
  speed: 1.5
  frame_rate: 2.0
depth: simulated
map: {layers: 3, resolution: 0.05, size: 256}
detector: {safety_radius: 0.6, keep_out_radius: 0.4, slope_max_deg: 10,
           rock_radius: 0.25, roughness_max: 0.1}
