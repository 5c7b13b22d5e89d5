# Closed-loop landing, case 3: a battery drop mid-flight -> emergency landing.
#
# The land_target terrain and route towards the target (24, 10, r = 2.5 m), but at
# t = 8 s the battery loses 78 % of its capacity (fault battery_drop). The remaining
# energy falls below the 20 % reserve, so the behaviour stops the mission and makes an
# emergency query (emergency=True) within the range the reserve still allows (capped at
# the fallback radius), goes there at once and lands, reporting any criteria the chosen
# spot fails (none when a valid site is in reach).
# Expected: case "emergency", an emergency event with its reason, touchdown before the
# battery is empty.
name: land_emergency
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
faults:
  - {t_s: 8.0, kind: battery_drop, fraction: 0.78}
seed: 1
