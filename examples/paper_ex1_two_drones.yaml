# Example 1 of the paper: two drones in the plane, static and moving obstacles.
#
# Built from the description of Fig. 6 of the paper by B. Sabetghadam, R. Cunha and A. Pascoal
# on real-time trajectory generation for multiple drones with Bezier curves. The coordinates
# are not taken from the paper: the numbers below are ours, chosen to reproduce the situation
# it describes:
#   * two drones whose straight paths cross at (10, 2), at the same moment if they fly them
#     at the same speed profile, so they must deconflict (safety distance 2 m);
#   * a static cylinder (pillar) and a static disc (sphere in 2-D) that narrow the corridor
#     around the crossing to 8 m (from y = -2 to y = 6 at x = 10);
#   * two moving obstacles that become known at t = 5.6 s and t = 6.8 s, the instants at which
#     the paper re-plans (receding horizon). Each of them conflicts with the minimum-jerk
#     trajectory planned before it appears, and a collision-free re-plan exists.
# Checked with a throwaway script (exact velocity/acceleration bounds and distances sampled at
# 201 instants, one free control point per drone): feasible even with every distance enlarged
# by 0.5 m, both with full knowledge of the obstacles and re-planning at 5.6 s and 6.8 s.
# With `constraints: hull` the velocity bound alone would need a duration of about 20 s or
# more (degree 6 leaves a single free control point).
name: paper_ex1_two_drones
frame: ned
dims: 2                    # planar: positions are [x north, y east] in metres
planner:
  degree: 6
  segments: 1
  duration: 15.0           # seconds; the drones fly about 20.4 m
  cost_derivative: 3       # minimum jerk
  constraints: adaptive
limits:
  v_max: 3.0               # m/s on each axis
  a_max: 3.0               # m/s^2 on each axis
  safety_distance: 2.0     # m, centre to centre
drones:
  - id: d1
    start: {position: [0.0, 0.0], velocity: [0.0, 0.0], acceleration: [0.0, 0.0]}
    goal: {position: [20.0, 4.0]}
  - id: d2
    start: {position: [0.0, 4.0], velocity: [0.0, 0.0], acceleration: [0.0, 0.0]}
    goal: {position: [20.0, 0.0]}
obstacles:
  # Static, known from the start.
  - {id: pillar, type: cylinder, center: [10.0, 7.5], radius: 1.5}
  - {id: disc, type: sphere, center: [10.0, -3.5], radius: 1.5}
  # Moving, centre = center + velocity * t; known from appear_at on.
  - id: walker1
    type: sphere
    center: [14.0, 10.5]   # at t = 0; crosses the drones' path heading west (-y)
    velocity: [0.0, -1.0]
    radius: 1.0
    appear_at: 5.6
  - id: walker2
    type: sphere
    center: [15.0, -6.0]   # at t = 0; comes from the west, heading east (+y)
    velocity: [0.0, 0.7]
    radius: 1.0
    appear_at: 6.8
