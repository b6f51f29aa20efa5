"""Entry point: ``python -m sim_crazyflie`` (see `sim_crazyflie.cli`)."""

from sim_crazyflie.cli import main

__all__ = ["main"]

if __name__ == "__main__":
    raise SystemExit(main())
