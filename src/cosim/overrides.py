"""Parameter overrides named `instance.param`, as `--set`, a study and cosim.api give
them, split by instance (light: the command line uses it before anything heavy loads)."""

from __future__ import annotations

from collections.abc import Mapping

from cosim.errors import ParameterError

Value = str | float | int | bool


def instance_overrides(parameters: Mapping[str, Value] | None,
                       ) -> dict[str, dict[str, Value]]:
    """{"instance.param": value} as the runner takes it: {instance: {param: value}}.
    ParameterError for a name that is not instance.param."""
    out: dict[str, dict[str, Value]] = {}
    for name, value in (parameters or {}).items():
        instance, dot, param = str(name).partition(".")
        if not dot or not instance or not param:
            raise ParameterError(f"--set expects instance.param=value, got '{name}={value}'")
        out.setdefault(instance, {})[param] = value
    return out
