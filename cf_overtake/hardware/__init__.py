"""Flying a policy on a Crazyflie 2.1, and the same code path in simulation.

The only package that imports cflib. Nothing is imported here, so
``import cf_overtake.hardware`` is cheap; use the modules:

=================== ==================================================================
module              what it holds
=================== ==================================================================
``conversions``     every unit and sign conversion: attitude command -> send_setpoint
                    arguments (thrust map included), stateEstimateZ packet <-> state
``link``            the link interface (estimate, battery, arm, setpoint, stop, stats)
``cflib_link``      the real link: radio probe, connection with timeouts, EKF + PID,
                    the 22-byte state log block, battery, link statistics
``sim_link``        the simulated link: the env's MuJoCo drone, firmware and radio model,
                    faults
``supervisor``      the safety supervisor (fence, stale estimate, envelope, link, battery)
``control``         host-side controllers: hover PID (take-off, landing), rotor-speed and
                    plan -> attitude setpoint
``policy_runner``   the policy each tick, within its deadline, with the overrun fallback
``flight``          one flight: arm, unlock, take off, policy, land, stop/notify
``telemetry``       flight log (NPZ, CSV), live terminal line, figures
``faults``          fault-injection campaign in simulation
``app``             what ``scripts/fly.py`` runs
=================== ==================================================================
"""
