"""Flying a policy on a Crazyflie 2.1, and the same code path in simulation.

The only package that imports cflib. Nothing is imported here, so
``import cf_overtake.hardware`` is cheap; use the modules:

=================== ==================================================================
module              what it holds
=================== ==================================================================
``conversions``     every unit and sign conversion: attitude command -> send_setpoint
                    arguments (thrust map included), stateEstimateZ packet <-> state
``link``            the link interface (estimate, battery, supervisor state, arm,
                    setpoint, stop, stats)
``link_health``     packet loss from the gaps of the state stream, retries apart
``cflib_link``      the real link: radio probe, connection with bounded waits, EKF + PID,
                    the 22-byte state log block, battery, supervisor, TOC cache
``sim_drone``       the simulated drone: MuJoCo model, onboard attitude loop, commander,
                    supervisor, estimator, battery (mass, motors, start offset)
``sim_link``        the ``--fast`` simulated link: the drone behind a modelled radio,
                    faults, simulated time
``virtual_cf``      the virtual Crazyflie behind cflib (``sim://`` CRTP driver): what
                    ``fly.py --sim`` flies through the radio's ``CflibLink``
``supervisor``      the safety supervisor (fence, stale estimate, envelope, link, battery)
``control``         host-side controllers: hover PID with a thrust observer (take-off,
                    landing), rotor-speed and plan -> attitude setpoint
``references``      take-off (climb, move, budget), landing and blind-landing references
``policy_runner``   the policy each tick, within its deadline, with the overrun fallback
``flight_config``   how to fly (``FlightConfig``) and how it ended (``FlightResult``)
``flight``          one flight: supervisor check, arm, unlock, take off, policy, land,
                    stop/notify
``telemetry``       flight log (NPZ, CSV), live terminal line, figures
``faults``          fault-injection campaign in simulation
``app``             what ``scripts/fly.py`` runs
=================== ==================================================================
"""
