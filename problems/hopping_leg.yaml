# A hopping leg: a 20 kg body on one leg of 20 kN/m, hopping 5 cm in place.
# The cycle (cycles/hop.csv) is written by cycles/make_hop.py, which states the
# hopper: edit its options and run it to design for your own hop.
# The report: codesign solve problems/hopping_leg.yaml (into results/hopping_leg/), then the
# nonlinear run through the hop beside it: codesign simulate problems/hopping_leg.yaml --duty-cycle
# --design results/hopping_leg/design.json
name: Hopping leg (20 kg, 20 kN/m leg, 5 cm hops)
requirements:
  force: 1500 N                   # above the cycle's 1190 N peak
  large_force_bandwidth: 2 Hz
  impedance: {max: 40 kN/m, up_to: 3 Hz}
  duty_cycle:
    file: cycles/hop.csv
    max_mean_power: 1200 W        # the supply's share for this leg
    tracking_error: 15 %          # of the peak force, over the hop
design:
  supply_pressure: 20 MPa
  valve_rated_flow: 9.7 L/min
  valve_bandwidth: 107 Hz
  spring_rate: {min: 5 kN/m, max: 2 MN/m}
  piston_area: {min: 0.5 cm^2, max: 5 cm^2}
  kappa: {min: 0.1, max: 100}
  I: {min: 0.01, max: 10}
objective:
  weights: {duty_power: 1, impedance: 1}   # the tracking error is held as a constraint
pareto: {objectives: [duty_mean_power, impedance], points: 6}
baseline: {spring_rate: 315 kN/m, piston_area: 1.29 cm^2, kappa: 2, I: 0.3}
