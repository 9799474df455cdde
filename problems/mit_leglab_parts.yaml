# The paper's task (see mit_leglab_prototype.yaml for where each number comes from), built
# from catalog parts: up to four die springs in parallel, as the prototype had (Fig 1), and
# a servo valve from a short list. The catalogs are illustrative: replace with a supplier's.
name: MIT Leg Lab task from catalog parts
catalog: {springs: catalogs/die_springs_iso10243.yaml, max_in_parallel: 4, valves: catalogs/servo_valves.yaml}
requirements:
  force: 2000 N
  speed: 0.5 m/s
  power: {force: 2000 N, speed: 0.5 m/s}
  large_force_bandwidth: 20 Hz
  force_bandwidth: 30 Hz
  impedance: {max: 10 kN/m, up_to: 3 Hz}
  force_resolution: 2 N
design:
  supply_pressure: 20 MPa
  valve_rated_flow: 9.7 L/min              # the continuous comparison's valve; each catalog valve replaces it
  valve_bandwidth: 107 Hz
  sensor_resolution: 1.6 um
  spring_rate: {min: 20 kN/m, max: 2 MN/m}
  piston_area: {min: 0.5 cm^2, max: 5 cm^2}
  kappa: {min: 0.1, max: 100}
  I: {min: 0.01, max: 10}
objective:
  weights: {large_force_bandwidth: 1, impedance: 1, power: 1}
pareto: {objectives: [large_force_bandwidth, impedance], points: 30}
baseline: {spring_rate: 315 kN/m, piston_area: 1.29 cm^2, kappa: 2, I: 0.3}
