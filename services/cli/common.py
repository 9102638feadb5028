"""Argument helpers shared by the commands: ``--config``, ``--set`` and the zenoh flags
(``--mode``, ``--connect``, ``--listen``, ``--cfg``, ``--instance``). They live in
``shared.bus.args`` so that services' own ``main(argv)`` parse exactly the same flags."""

from shared.bus.args import add_bus_arguments, config_from_args

__all__ = ["add_bus_arguments", "config_from_args"]
