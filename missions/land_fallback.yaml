# Closed-loop landing, case 2: target area full of boulders -> fallback to a seen site.
#
# The same 30 m x 20 m terrain, but the target circle (24, 10, r = 2.5 m) lies in a dense
# boulder field (0.5-0.9 m rocks, 1.2 per m², region 20-28 m x 6-14 m). The vehicle flies
# east at 5 m from (3, 10) straight over the target, so the target is observed: the query
# answers no_valid_site. The behaviour queries around its position with the fallback radius
# among the sites seen so far (the take-off point counts as one), takes the highest-score
# site within the remaining range (with reserve), re-evaluates it 3 m before arrival
# and lands.
# Expected: case "fallback", touchdown outside the boulder field on truly safe ground.
name: land_fallback
terrain:
  size: [30.0, 20.0]
  resolution: 0.02
  undulation: {amplitude: 0.1, wavelength: 12.0, octaves: 2}
  rocks:
    - {density: 0.05, sfd: {d_min: 0.12, d_max: 0.4, exponent: 2.5}}
    - {density: 1.2, sfd: {d_min: 0.5, d_max: 0.9, exponent: 1.5}, region: [20.0, 6.0, 28.0, 14.0]}
  seed: 3
flight:
  waypoints: [[3.0, 10.0, 5.0], [24.0, 10.0, 5.0]]
  frame_rate: 2.0
camera: {width: 320, height: 240, hfov_deg: 100}
map: {layers: 3, resolution: 0.06, size: 256}
detector: {safety_radius: 0.7, keep_out_radius: 0.5, slope_max_deg: 10,
           rock_radius: 0.25, roughness_max: 0.05}
vehicle: {max_speed: 2.0, max_accel: 1.0, battery_wh: 40.0, reserve_fraction: 0.2}
landing: {x: 24.0, y: 10.0, radius: 2.5, survey_height: 4.0, overlap: 0.3,
          fallback_radius: 25.0, reevaluate_distance: 3.0, cruise_height: 5.0}
seed: 1
