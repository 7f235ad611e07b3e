"""Which link each ``scripts/fly.py`` mode flies.

=========================== ================================================================
options                     link
=========================== ================================================================
(none)                      :class:`~cf_overtake.hardware.cflib_link.CflibLink`, Crazyradio
``--sim``                   the same ``CflibLink`` through cflib to the virtual Crazyflie
                            (:mod:`cf_overtake.hardware.virtual_cf`), real time
``--sim --fast``,           :class:`~cf_overtake.hardware.sim_link.SimLink`, simulated time
``--faults``                (as fast as possible)
``--obstacle-uri URI``      a second ``CflibLink`` for the obstacle Crazyflie (the radio)
``--sim                     two virtual Crazyflies in one MuJoCo world
--sim-obstacle-drone``      (:mod:`~cf_overtake.hardware.two_drone_world`), a ``CflibLink``
                            each, real time
=========================== ================================================================
"""

from __future__ import annotations

from typing import Any

from cf_overtake.envs.scenarios import Scenario
from cf_overtake.hardware.fly_args import SIM_DRONE_FIELDS, FlyArgs
from cf_overtake.hardware.link import Link

__all__ = ["make_link", "make_links", "sim_config", "virtual_pair"]


def _faults(args: FlyArgs) -> Any:
    from cf_overtake.hardware.sim_link import FaultPlan

    return FaultPlan(
        link_drop_at_s=args.link_drop_at_s,
        packet_loss=args.packet_loss,
        latency_spike_at_s=args.latency_spike_at_s,
        freeze_estimator_at_s=args.freeze_estimator_at_s,
    )


def sim_config(args: FlyArgs, realtime: bool) -> Any:
    """The ``--fast`` path's simulated link (and the fault campaign's)."""
    from cf_overtake.hardware.sim_link import RadioModel, SimLinkConfig

    radio = RadioModel(
        uplink_latency_s=args.uplink_ms / 1e3, downlink_latency_s=args.downlink_ms / 1e3
    )
    drone = _drone_config(args)
    return SimLinkConfig(
        realtime=realtime,
        radio=radio,
        faults=_faults(args),
        seed=args.seed,
        **{name: getattr(drone, name) for name in SIM_DRONE_FIELDS.values()},
    )


def _drone_config(args: FlyArgs) -> Any:
    from cf_overtake.hardware.drone_config import DroneConfig

    return DroneConfig(**{drone: getattr(args, name) for name, drone in SIM_DRONE_FIELDS.items()})


def _virtual_crazyflie(args: FlyArgs, scenario: Scenario) -> Link:
    """``--sim`` without ``--fast``: the virtual Crazyflie behind the real cflib stack,
    flown by the same :class:`CflibLink` as the radio (real time)."""
    from cf_overtake.hardware.cflib_link import CflibLink
    from cf_overtake.hardware.virtual_cf.driver import (
        VirtualCrazyflieConfig,
        VirtualRadio,
        install,
        register,
        running_firmware,
    )
    from cf_overtake.hardware.virtual_cf.firmware import FirmwareOptions

    install()
    config = VirtualCrazyflieConfig(
        scenario,
        drone=_drone_config(args),
        firmware_options=FirmwareOptions(silent_params=args.sim_silent_params),
        radio=VirtualRadio(
            uplink_latency_s=args.uplink_ms / 1e3,
            downlink_latency_s=args.downlink_ms / 1e3,
            attempt_loss=args.sim_attempt_loss,
        ),
        faults=_faults(args),
        seed=args.seed,
    )
    uri = register(config)

    def truth() -> Any:
        firmware = running_firmware(uri)
        return None if firmware is None else firmware.true_state()

    return CflibLink(uri, probe=False, param_timeout_s=args.param_timeout_s, truth=truth)


def _virtual_pair(args: FlyArgs, scenario: Scenario) -> tuple[Link, Link]:
    """``--sim --sim-obstacle-drone``: two virtual Crazyflies in one world, each behind
    cflib on its own link (the ego's radio settings and faults on the ego's link)."""
    from cf_overtake.hardware.two_drone_world import TwoDroneWorldConfig
    from cf_overtake.hardware.virtual_cf.driver import VirtualCrazyflieConfig, VirtualRadio
    from cf_overtake.hardware.virtual_cf.firmware import FirmwareOptions

    radio = VirtualRadio(
        uplink_latency_s=args.uplink_ms / 1e3,
        downlink_latency_s=args.downlink_ms / 1e3,
        attempt_loss=args.sim_attempt_loss,
    )
    ego = VirtualCrazyflieConfig(
        scenario,
        firmware_options=FirmwareOptions(silent_params=args.sim_silent_params),
        radio=radio,
        faults=_faults(args),
        seed=args.seed,
    )
    obstacle = VirtualCrazyflieConfig(scenario, radio=radio, seed=args.seed + 1)
    world = TwoDroneWorldConfig(scenario, ego=_drone_config(args), seed=args.seed)
    ego_link, obstacle_link, _ = virtual_pair(world, ego, obstacle, args.param_timeout_s)
    return ego_link, obstacle_link


def virtual_pair(
    world: Any, ego: Any, obstacle: Any, param_timeout_s: float
) -> tuple[Any, Any, str]:
    """Two ``CflibLink`` to two virtual Crazyflies of one world (settings
    ``TwoDroneWorldConfig``, each link's ``VirtualCrazyflieConfig``), each logging its
    drone's true state: (ego link, obstacle link, the ego's URI)."""
    from cf_overtake.hardware.cflib_link import CflibLink
    from cf_overtake.hardware.two_drone_world import EGO, OBSTACLE
    from cf_overtake.hardware.virtual_cf.driver import install, register_two_drones, running_world

    install()
    uris = register_two_drones(world, ego, obstacle)

    def truth(uri: str, role: str) -> Any:
        def read() -> Any:
            live = running_world(uri)
            return None if live is None else live.drone(role).true_state()

        return read

    ego_link, obstacle_link = (
        CflibLink(uri, probe=False, param_timeout_s=param_timeout_s, truth=truth(uri, role))
        for uri, role in zip(uris, (EGO, OBSTACLE), strict=True)
    )
    return ego_link, obstacle_link, uris[0]


def make_links(args: FlyArgs, scenario: Scenario) -> tuple[Link, Link | None]:
    """The ego's link and the obstacle drone's (None: the planned obstacle)."""
    if args.sim and args.sim_obstacle_drone:
        return _virtual_pair(args, scenario)
    ego = make_link(args, scenario)
    if args.obstacle_uri is None:
        return ego, None
    from cf_overtake.hardware.cflib_link import CflibLink

    return ego, CflibLink(args.obstacle_uri, param_timeout_s=args.param_timeout_s)


def make_link(args: FlyArgs, scenario: Scenario) -> Link:
    if args.sim and args.fast:
        from cf_overtake.hardware.sim_link import SimLink

        return SimLink(scenario, sim_config(args, realtime=False))
    if args.sim:
        return _virtual_crazyflie(args, scenario)
    from cf_overtake.hardware.cflib_link import CflibLink

    return CflibLink(args.uri, param_timeout_s=args.param_timeout_s)
