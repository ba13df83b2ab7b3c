# Like the paper's Blue course: about 3150 m over hills; smooth gravel that turns to cobbles where
# the trail is steep; 2.5 m rocky shoulders (cobbles strewn with stones of 0.25-0.45 m: rigid, but
# below the 0.5 m lethal height), then 1 m vegetation on both sides with trees and boulders.
name: blue
description: Blue - 3150 m hilly loop, smooth gravel to cobbles on slopes, rocky shoulders, 1 m vegetation
seed: 6
background: tall_vegetation
hills: {amplitude_m: 9.0, wavelength_m: 260.0}
features:
  - {type: path, name: shoulder, class: cobbles, width_m: 9.5, smooth: 3,
     points: [[0, 0], [12, 93], [-101, 163], [-235, 205], [-308, 277], [-452, 279], [-567, 360],
              [-746, 435], [-841, 294], [-948, 244], [-1139, 228], [-1205, 140], [-1218, 46],
              [-1106, -37], [-1166, -131], [-1157, -236], [-898, -208], [-842, -296], [-680, -231],
              [-576, -273], [-481, -227], [-295, -288], [-265, -189], [-49, -180], [-3, -91], [5, -65]]}
  - {type: path, name: trail, class: fine_gravel, width_m: 4.5, smooth: 3,
     on_slope: {class: cobbles, min_grade: 0.06},
     points: [[0, 0], [12, 93], [-101, 163], [-235, 205], [-308, 277], [-452, 279], [-567, 360],
              [-746, 435], [-841, 294], [-948, 244], [-1139, 228], [-1205, 140], [-1218, 46],
              [-1106, -37], [-1166, -131], [-1157, -236], [-898, -208], [-842, -296], [-680, -231],
              [-576, -273], [-481, -227], [-295, -288], [-265, -189], [-49, -180], [-3, -91], [5, -65]]}
scatter:
  - {kind: stone, density_per_100m2: 3.0, within_features: [shoulder], clear_of: [trail], clearance_m: 0.3}
  - {kind: tree, density_per_100m2: 0.4, within_classes: [tall_vegetation], clear_of: [trail], clearance_m: 1.5}
  - {kind: rock, density_per_100m2: 0.15, within_classes: [tall_vegetation], clear_of: [trail], clearance_m: 1.5}
  - {kind: log, density_per_100m2: 0.05, within_classes: [tall_vegetation], clear_of: [trail], clearance_m: 1.5}
route: {feature: trail}
waypoint_spacing_m: 50
