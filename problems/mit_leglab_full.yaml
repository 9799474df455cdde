# The MIT Leg Lab hydro-elastic prototype as built (Robinson & Pratt, ICRA 2000, shared/reference/),
# with the terms the paper's eqs 1-3 leave out: the single-rod cylinder of Table I, compressible oil,
# the piston's mass, the servo valve's second-order stage and a digital PI.  The requirements are the
# prototype task's (problems/mit_leglab_prototype.yaml) plus a gain margin and passivity.
name: MIT Leg Lab hydro-elastic prototype, completed plant
requirements:
  force: 2000 N                            # V-C: "a max force of 2000N" (now in both directions)
  speed: 0.5 m/s                           # V-C: "a max speed of 0.5m/s"
  power: {force: 2000 N, speed: 0.5 m/s}   # V-C: 1 kW on eq 7's curve
  large_force_bandwidth: 20 Hz             # as the prototype task
  force_bandwidth: 30 Hz
  impedance: {max: 10 kN/m, up_to: 3 Hz}
  force_resolution: 2 N
  gain_margin: 6 dB                        # the usual floor of a design review
  passive: {up_to: 100 Hz}                 # coupled-stable with any passive environment in the gait and contact band
  # phase_margin (45 deg) and resonance_peak (3 dB) take their defaults
design:
  supply_pressure: 20 MPa                  # Fig 1 / V-C
  valve_rated_flow: 9.7 L/min              # Table I: 1.25 m/s x 1.29 cm^2 (MOOG series 30)
  valve_bandwidth: 107 Hz                  # the first-order stage of eq 1 (V = 4.4 at omega_o = 152 rad/s)
  valve_natural_frequency: 800 Hz          # Figs 6-7: "the 800 Hz pole pair", the "full third order" valve
  valve_damping: 0.15                      # Fig 6: "light damping on 800 Hz resonance", lighter than the model's
  sensor_resolution: 1.6 um                # Table I
  rod_diameter: 6.4 mm                     # Table I: A1 1.29 cm^2, A2 0.97 cm^2, so pi d^2/4 = 0.32 cm^2
  bulk_modulus: 1 GPa                      # mineral oil ~1.5 GPa, effective ~1 GPa with hoses and entrained air
  oil_volume: 4 cm^3                       # per chamber incl. the valve manifold's passages (valve on the cylinder)
  piston_mass: 0.1 kg                      # piston, rod and spring seat between the oil column and the spring
  hydraulic_damping: 0.1                   # DESIGN.md default: leakage and seal friction
  control_rate: 2 kHz                      # a typical digital force loop of the period
  control_delay: 100 us                    # computation and I/O within a fifth of the 500 us sample period
  spring_rate: {min: 20 kN/m, max: 2 MN/m}
  piston_area: {min: 0.5 cm^2, max: 5 cm^2}
  kappa: {min: 0.1, max: 100}
  I: {min: 0.01, max: 10}
objective:
  weights: {large_force_bandwidth: 1, impedance: 1, power: 1}
pareto: {objectives: [large_force_bandwidth, impedance], points: 12}
baseline: {spring_rate: 315 kN/m, piston_area: 1.29 cm^2, kappa: 2, I: 0.3}   # Table I side A1; IV-C's kappa, I
