"""A config field with its help text: the one way the config dataclasses declare an option.

``option(default, help, **metadata)`` is a ``dataclasses.field`` whose metadata carries the
help (the generated ``train.py`` flag's) and any marks ``nsjax.config`` reads (``cli=False``: no
flag; ``choices``; ``per_env``: the env fact that sets the default; ``env_option``). Below the
configs (``nsjax.config``, the terms' ``nsjax/novelty/*_config.py``) and JAX-free.
"""

from __future__ import annotations

from dataclasses import field
from typing import Any


def option(default: Any, help: str, **kw) -> Any:
    return field(default=default, metadata={"help": help, **kw})
