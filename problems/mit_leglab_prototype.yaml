# The MIT Leg Lab hydro-elastic actuator: Robinson & Pratt, "Force Controllable
# Hydro-Elastic Actuator", ICRA 2000 (shared/reference/). The task is the paper's
# guideline (section V-C); the baseline is the prototype as built (Table I, side A1).
name: MIT Leg Lab hydro-elastic prototype
requirements:
  force: 2000 N                            # V-C: "a max force of 2000N"
  speed: 0.5 m/s                           # V-C: "a max speed of 0.5m/s"
  power: {force: 2000 N, speed: 0.5 m/s}   # V-C: "output power to be 1kW" = 2000 N x 0.5 m/s, on eq 7's curve
  large_force_bandwidth: 20 Hz             # below the prototype's 25 Hz (IV-C), kept as the floor a review
                                           # would accept for legged-robot stance forces
  force_bandwidth: 30 Hz                   # small-signal force loop above the large-force break (Fig 7 shows more)
  impedance: {max: 10 kN/m, up_to: 3 Hz}   # gait band <= 3 Hz; a 10 N finger push moves the output 1 mm
                                           # ("backdrivable with finger force", V-C); the prototype gives 7.5 kN/m
  force_resolution: 2 N                    # 0.1 % of the 2000 N rating; the prototype resolves 0.5 N (Table I)
  # phase_margin (45 deg) and resonance_peak (3 dB) take their defaults
design:
  supply_pressure: 20 MPa                  # Fig 1 / V-C: 20 MPa source
  valve_rated_flow: 9.7 L/min              # Table I: 1.25 m/s no-load speed x 1.29 cm^2 = 9.68 L/min (MOOG series 30)
  valve_bandwidth: 107 Hz                  # V = 4.4 at omega_o = 152 rad/s (IV-C): 1/(2 pi tau_v) = 4.4 x 152 / 2 pi
  sensor_resolution: 1.6 um                # Table I: 0.5 N min force / 315 kN/m (Novotechnik potentiometer)
  spring_rate: {min: 20 kN/m, max: 2 MN/m} # die-spring stacks from one soft spring to four stiff ones in parallel
  piston_area: {min: 0.5 cm^2, max: 5 cm^2} # catalogue bores of about 8 to 25 mm
  kappa: {min: 0.1, max: 100}
  I: {min: 0.01, max: 10}
objective:
  weights: {large_force_bandwidth: 1, impedance: 1, power: 1}
pareto: {objectives: [large_force_bandwidth, impedance], points: 40}
baseline: {spring_rate: 315 kN/m, piston_area: 1.29 cm^2, kappa: 2, I: 0.3}   # Table I side A1; IV-C's kappa, I
