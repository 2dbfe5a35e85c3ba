"""A controller's ``tuning_file`` handed over as the gain parameters it holds.

Two places need the file's gains rather than its path: an SSP (a path on this machine
cannot travel in an archive) and a standalone C FMU (fmus/c/, which reads no TOML). The
FMU takes gain parameters over its tuning as it would the file's gains, so a run with the
gains is the run with the file; a gain the scenario sets itself still wins.
"""

from __future__ import annotations

from typing import Any

from cosim.component_checks import catalog_role


def inline_tuning_file(model_name: str, variables, values: dict[str, Any]) -> dict[str, Any]:
    """``values`` with a controller's ``tuning_file`` replaced by the gains it holds.

    Parameters
    ----------
    model_name : str
        The FMU's model name (a controller of the set, ``fmus.catalog``; any other model's
        values come back unchanged).
    variables : dict
        The FMU's variables by name: only gains it has are set.
    values : dict
        Parameter (and start) values by variable name, already checked at load time (so the
        file is readable, for this gimbal and strategy).

    Returns
    -------
    dict
        A new dict: the file's gains first, then every other value of ``values``.
    """
    from controllers.tuning_file import read_tuning_file

    path = values.get("tuning_file")
    role = catalog_role(model_name)
    if not path or role is None or role[0] != "controller":
        return dict(values)
    gains = read_tuning_file(path, role[1], role[2])
    rest = {k: v for k, v in values.items() if k != "tuning_file"}
    return {**{g: v for g, v in gains.items() if g in variables}, **rest}
