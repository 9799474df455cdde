# Knee actuator of an 80 kg hydraulic quadruped: a linear cylinder on a 30 mm lever.
# The numbers are engineering estimates, not one robot's data sheet; each says how it was made.
# With the manufacturing spread of its parts (issue 14): the design must hold for the knee that is built.
name: Hydraulic quadruped knee, toleranced parts
requirements:
  force: 2500 N                            # trotting: ~2 x body weight on a stance leg (1600 N) x 1.5 lever ratio
  speed: 0.3 m/s                           # 10 rad/s knee swing x 30 mm lever
  power: {force: 1500 N, speed: 0.25 m/s}  # mid-stance push-off, 375 W at the cylinder
  large_force_bandwidth: 10 Hz             # stance forces of a 2-3 Hz trot and their first harmonics
  force_bandwidth: 25 Hz                   # small-signal force loop for impact rejection
  impedance: {max: 15 kN/m, up_to: 2 Hz}   # compliant touchdown: 15 N per mm of unplanned leg motion at gait rates
  force_resolution: 2 N                    # 0.08 % of the force rating
  spring_travel: 10 mm                     # room for the spring stack inside the shank
design:
  supply_pressure: 16 MPa                  # a mobile hydraulic power unit's usual working pressure
  valve_rated_flow: {min: 1 L/min, max: 8 L/min}   # the miniature servo-valve range a leg can carry
  valve_bandwidth: 250 Hz                  # miniature servo valves reach about this (-90 deg point)
  valve_rated_current: 10 mA               # a typical torque-motor rating, for the physical PI gains
  sensor_resolution: 2 um                  # a magnetic linear encoder on the spring
  spring_rate: {min: 20 kN/m, max: 3 MN/m}
  piston_area: {min: 0.5 cm^2, max: 4 cm^2}
  kappa: {min: 0.1, max: 100}
  I: {min: 0.01, max: 10}
objective:
  weights: {large_force_bandwidth: 1, impedance: 1, power: 1}
pareto: {objectives: [large_force_bandwidth, impedance], points: 30}
baseline: {spring_rate: 1 MN/m, piston_area: 1.8 cm^2, valve_rated_flow: 5 L/min, kappa: 2, I: 0.3}  # a stiff first guess
tolerances:
  spring_rate: 10 %                        # ISO 10243 die springs: catalogues (Fibro, Raymond, Danly) state the rate to ±10 %
  valve_rated_flow: 10 %                   # servo-valve data sheets (e.g. Moog G761, D633) give rated flow ±10 % unit to unit
  supply_pressure: {minus: 10 %, plus: 0 %}  # a mobile pump's compensator droop plus hose losses under full flow: up to 10 % below the setting, never above (relief valve)
  valve_bandwidth: {minus: 20 %, plus: 10 %} # data sheets state a "typical" -90 deg frequency; it falls with supply pressure and signal amplitude (Moog: typical values at rated pressure)
robust: {method: worst_case}
