# Closed-loop landing, case 1: target in an unseen area -> survey -> land.
#
# A 30 m x 20 m gently undulating terrain with sparse small rocks. The vehicle takes off at
# (3, 10), flies east at 5 m to (12, 10) and then asks for a landing site in the target
# circle (24, 10, r = 2.5 m), which its camera has not seen yet (the 320 x 240 image spans
# about 12 m along track, so it ends near x = 18 m). The query answers insufficient_data,
# so the behaviour flies a lawnmower over the circle at 4 m (line spacing = cross-track
# swath x (1 - overlap)), queries again and lands at the valid site nearest the centre.
# Expected: case "target", a survey event, touchdown inside the circle on truly safe ground.
# Run: python -c "from navcore.closed_loop import fly_closed_loop; ..." (see tests).
name: land_target
terrain:
  size: [30.0, 20.0]
  resolution: 0.02
  undulation: {amplitude: 0.1, wavelength: 12.0, octaves: 2}
  rocks: {density: 0.05, sfd: {d_min: 0.12, d_max: 0.4, exponent: 2.5}}
  seed: 3
flight:
  waypoints: [[3.0, 10.0, 5.0], [12.0, 10.0, 5.0]]
  frame_rate: 2.0
camera: {width: 320, height: 240, hfov_deg: 100}
map: {layers: 3, resolution: 0.06, size: 256}
detector: {safety_radius: 0.7, keep_out_radius: 0.5, slope_max_deg: 10,
           rock_radius: 0.25, roughness_max: 0.05}
vehicle: {max_speed: 2.0, max_accel: 1.0, battery_wh: 40.0, reserve_fraction: 0.2}
landing: {x: 24.0, y: 10.0, radius: 2.5, survey_height: 4.0, overlap: 0.3,
          fallback_radius: 25.0, reevaluate_distance: 3.0, cruise_height: 5.0}
seed: 1
