"""The one error type for bad user input (a CLI flag, a config key, a file).

``ConfigError`` is a ``ValueError`` whose message starts with what the user
typed (``--duration: ...``, ``simulation.dt: ...``, ``gains.json: kp[0] ...``);
the command line reports it as one line with exit code 2.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A bad user-supplied value; the message starts with the flag, key or file at fault."""
