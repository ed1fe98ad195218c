# Baseline for ablations: straight lines start -> grasp -> place -> start, ignoring the occupancy.
name: linear               # astar_chomp | astar | linear
points_per_path: 48
