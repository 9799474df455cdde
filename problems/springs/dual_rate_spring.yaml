# A backdrivable, yet stiff-at-large-force actuator: the paper's closing conjecture.
#
# The trade.  At large force the actuator must be quick: ω_o = k Q_o/(P_s A²) ≥ 20 Hz at
# 1500 N needs a stiff spring (with A ≥ 1500 N / 7 MPa and Q_o ≤ 20 L/min, k ≳ 120 kN/m).
# At small forces (0–100 N, where a person or the ground touches it) the impedance up to
# 30 Hz, which lies above the force loop's crossover at small force, is about the spring
# rate itself: it must stay below 25 kN/m, so a linear spring must be soft.  No single rate
# does both (`codesign solve` with `spring_rate: {min: 4.5 kN/m, max: 5 MN/m}` exits 3).
# A dual-rate stack does: a soft die spring in series with a stiff one, the soft one solid
# above the transition force, gives k(0) = k_soft k_stiff/(k_soft + k_stiff) for the small
# forces and k_stiff for the large ones, with the same physical PI gains.  The travel bound
# keeps the soft stage honest (a very soft spring would otherwise swallow centimetres).
#
# Note the trade at fixed physical gains: a softer spring lowers the force loop's natural
# frequency, so *below* that loop's crossover it raises the impedance (try the band at 3 Hz:
# there the profile gains nothing on the linear spring); the soft stage pays off where the
# impedance is the spring itself, above the small-force crossover.
#
# In its own folder (the linear reports' tests glob problems/*.yaml).  `solve` (with `--simulate`),
# `pareto`, `sweep` (also `--vary design.spring.transition_force.min=…`) and `simulate --design
# <solve's design.json>` handle the nonlinear spring; the report is report.md and report.html.
name: dual-rate spring, backdrivable and stiff
requirements:
  force: 1500 N
  spring_travel: 40 mm
  impedance: {max: 25 kN/m, up_to: 30 Hz, force_range: [0 N, 100 N]}
  large_force_bandwidth: {min: 20 Hz, at_force: 1500 N}
design:
  spring:
    type: dual_rate
    soft_rate: {min: 5 kN/m, max: 500 kN/m}
    stiff_rate: {min: 50 kN/m, max: 5 MN/m}
    transition_force: {min: 50 N, max: 1500 N}
  supply_pressure: 7 MPa
  valve_rated_flow: {min: 0.1 L/min, max: 20 L/min}
  valve_bandwidth: 100 Hz
  piston_area: {min: 1 cm^2, max: 10 cm^2}
  kappa: {min: 0.1, max: 100}
  I: {min: 0.01, max: 10}
