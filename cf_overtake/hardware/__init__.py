"""Flying a policy on a Crazyflie 2.1, and the same code path in simulation.

The only package that imports cflib. Nothing is imported here, so
``import cf_overtake.hardware`` is cheap; use the modules:

=================== ==================================================================
module              what it holds
=================== ==================================================================
``conversions``     every unit and sign conversion: attitude command -> send_setpoint
                    arguments (thrust map included), stateEstimateZ packet <-> state
``link``            the link interface (estimate, battery, supervisor state, arm,
                    setpoint, stop, stats); ``HighLevelCommander``, what flies the
                    obstacle drone (take-off, go-to, land, stop, the stop watchdog)
``link_health``     packet loss from the gaps of the state stream, retries apart
``cflib_link``      the real link: connection with bounded waits, callbacks, the Link
                    API (commander, supervisor, stats), from the three below
``cflib_radio``     cflib's drivers, the radio scan, URI and TOC-cache defaults, the
                    bounded cflib call
``cflib_params``    the EKF and PID controller parameters, the EKF reset
``cflib_logs``      the log blocks: the 22-byte state block, the battery
``drone_config``    the simulated drone's settings and their defaults (``DroneConfig``,
                    the battery's ``VBAT_AT_REST_V``), no MuJoCo
``sim_drone``       the simulated drone: MuJoCo model, onboard attitude loop, commander,
                    supervisor, estimator, battery (mass, motors, start offset); its
                    own world or a ``DroneBody`` of a shared one
``sim_high_level``  the simulated firmware's high-level commander (planner, take-off,
                    go-to, land, stop)
``two_drone_world`` the ego and the obstacle drone in one MuJoCo world: contacts
                    between them, downwash both ways, one clock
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
``flight``          one flight's state machine: unlock, take off, policy, land, abort,
                    stop/notify on every exit
``obstacle_drone``  the obstacle of a flight: the planned path, or a Crazyflie flown by
                    its high-level commander and seen as measured
``flight_checks``   before it flies: a settled estimate, the firmware supervisor, arming
``flight_report``   the result's figures from the flight log (clearance, setpoint steps)
``telemetry``       flight log (NPZ, CSV), live terminal line, figures
``faults``          fault-injection campaign in simulation
``two_drone_faults`` its two-drone cases (the obstacle's link, drift, early landing)
``fly_args``        ``scripts/fly.py``'s arguments (``FlyArgs``) and their checks
``fly_cli``         its command line, derived from ``FlyArgs``
``fly_links``       which link each mode flies
``fly_policy``      which policy it flies (the MPC: ``agents/mpc_fly.toml``)
``app``             what ``scripts/fly.py`` runs
=================== ==================================================================
"""
