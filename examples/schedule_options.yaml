# Alternatives for `flexdrake schedule recover examples/schedule.csv --options ...`:
# each activity's options (duration_h, cost); keeping the current duration costs 0.
A110: [{label: two_crews, duration_h: 7, cost: 6000}, {label: hydraulic_shears, duration_h: 9, cost: 2500}]
A120: [{label: second_shift, duration_h: 6, cost: 3000}]
A130: [{label: on_site_assay_lab, duration_h: 4, cost: 2000}]
A170: [{label: two_teams, duration_h: 5, cost: 1500}]
