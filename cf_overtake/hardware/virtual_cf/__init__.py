"""A virtual Crazyflie behind cflib: the firmware's CRTP protocol over a modelled radio.

=============== ==========================================================================
module          what it holds
=============== ==========================================================================
``toc``         parameter and log tables of contents (TOC v2, the firmware's type codes)
``firmware``    the CRTP ports cflib talks to, with the simulated drone behind them
``driver``      the cflib link driver (``sim://<name>`` URIs), the radio, the registry
=============== ==========================================================================

    from cf_overtake.hardware.virtual_cf.driver import VirtualCrazyflieConfig, install, register
    install()
    uri = register(VirtualCrazyflieConfig(scenario))
    with CflibLink(uri, probe=False) as link: ...   # cflib all the way down
"""
