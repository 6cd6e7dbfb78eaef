"""Subcommands beyond the core ones, one module each, registered by :mod:`postgrasp.cli`.

Each module defines ``register(sub, parser_class, formatter_class)``; it must
import optional back-ends (MuJoCo, Ray, Dynamixel, MCAP) only inside the
command functions, so ``postgrasp --help`` works without them.
"""
