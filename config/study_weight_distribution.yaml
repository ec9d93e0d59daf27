# fourwd-sim study config/study_weight_distribution.yaml --out study_out
# The report's first question "depending on the parameters": steering and lateral-
# acceleration limits over weight distribution and CoG height, realistic car, three
# speeds, dry and wet asphalt. Maps of the result: docs/study.md.
params: config/model_car_realistic.yaml
vary:
  front_axle_load_share: {from: 0.35, to: 0.65, steps: 7}   # l_r / (l_f + l_r)
  vehicle.cog_height: {from: 0.0, to: 0.06, steps: 4}       # m
surfaces: [dry_asphalt, wet_asphalt]
speeds: [2.0, 4.0, 6.0]
measures: [limits]
max_side_slip_deg: 5.0
