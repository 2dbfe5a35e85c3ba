"""Recordings beside results.csv (``gimbal run --format``): ASAM MDF 4.10 through asammdf
and MATLAB .mat through scipy.io. results.csv stays the fixed interface; these hold the same
values, bit for bit, with each variable's unit and description from its FMU's model
description.

:data:`FORMATS` is the one list of formats: ``--format`` takes its keys.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cosim.master import RunResult

#: the longest name MATLAB accepts (namelengthmax)
MATLAB_NAME_LENGTH = 63
#: MATLAB's reserved words (iskeyword), which cannot name a variable or a field
MATLAB_KEYWORDS = frozenset((
    "break", "case", "catch", "classdef", "continue", "else", "elseif", "end", "for",
    "function", "global", "if", "otherwise", "parfor", "persistent", "return", "spmd",
    "switch", "try", "while"))


def channel_info(result: RunResult) -> list[tuple[str, str, str]]:
    """(column, unit, description) of every column of ``result``: ``time`` in s, each
    recorded variable as its FMU's model description declares it ("" where it has none)."""
    info = [("time", "s", "Simulated time of the communication point")]
    for comp, var in result.scenario.record:
        v = result.scenario.components[comp].variables[var]
        info.append((f"{comp}.{var}", v.unit or "", v.description or ""))
    return info


def write_mf4(result: RunResult, path: Path) -> Path:
    """One MDF 4.10 channel group: the time as its master channel, one float64 channel per
    recorded variable, named ``component.variable``, with unit and description (comment)."""
    from asammdf import MDF, Signal

    t = np.ascontiguousarray(result.column("time"))
    mdf = MDF(version="4.10")
    signals = [Signal(np.ascontiguousarray(result.column(name)), t, unit=unit, name=name,
                      comment=description)
               for name, unit, description in channel_info(result)[1:]]
    if signals:
        mdf.append(signals, acq_name=result.scenario.name,
                   comment=f"gimbal run {result.scenario.path.name}")
    mdf.save(path, overwrite=True)
    mdf.close()
    return path


def matlab_names(columns: list[str]) -> list[str]:
    """A valid, distinct MATLAB name for each column: letters, digits and underscores,
    starting with a letter, at most :data:`MATLAB_NAME_LENGTH` characters, no reserved
    word (``inner_plant.position`` -> ``inner_plant_position``)."""
    names: list[str] = []
    taken: set[str] = set()
    for column in columns:
        name = re.sub(r"\W", "_", column, flags=re.ASCII)
        if not name or not name[0].isalpha():
            name = "v_" + name
        if name in MATLAB_KEYWORDS:
            name += "_"
        name = name[:MATLAB_NAME_LENGTH]
        base, k = name, 2
        while name in taken:
            suffix = f"_{k}"
            name = base[:MATLAB_NAME_LENGTH - len(suffix)] + suffix
            k += 1
        taken.add(name)
        names.append(name)
    return names


#: the .mat file's structs about the columns (their fields: the columns' MATLAB names)
MAT_STRUCTS = ("units", "descriptions", "names")


def write_mat(result: RunResult, path: Path) -> Path:
    """A MATLAB 5 .mat file: one column vector (double) per column of results.csv under its
    :func:`matlab_names` name, and the structs ``units``, ``descriptions`` and ``names``
    (the column each variable holds), with a field per variable."""
    from scipy.io import savemat

    info = channel_info(result)
    # the structs' names first, so that no column takes one of them (a column is "time"
    # or "component.variable", whose name has an underscore: none does)
    names = matlab_names([*MAT_STRUCTS, *(c for c, _, _ in info)])[len(MAT_STRUCTS):]
    content: dict = {n: np.ascontiguousarray(result.column(c)).reshape(-1, 1)
                     for n, (c, _, _) in zip(names, info, strict=True)}
    content["units"] = {n: unit for n, (_, unit, _) in zip(names, info, strict=True)}
    content["descriptions"] = {n: d for n, (_, _, d) in zip(names, info, strict=True)}
    content["names"] = {n: c for n, (c, _, _) in zip(names, info, strict=True)}
    savemat(path, content, long_field_names=True, do_compression=False, oned_as="column")
    return path


#: ``--format`` value -> (file name, writer)
FORMATS: dict[str, tuple[str, Callable[[RunResult, Path], Path]]] = {
    "mf4": ("results.mf4", write_mf4),
    "mat": ("results.mat", write_mat),
}


def write_formats(result: RunResult, out: Path, formats: list[str]) -> list[Path]:
    """The recordings of ``formats`` (keys of :data:`FORMATS`) in ``out``."""
    paths = []
    for fmt in dict.fromkeys(formats):
        name, writer = FORMATS[fmt]
        paths.append(writer(result, out / name))
    return paths
