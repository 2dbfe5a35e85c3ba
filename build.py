"""Build the FMUs and, with --kind firmware, the firmware: the command line of
:mod:`fmus.build` (which documents its options), run from the top of the layers
(docs/design.md), where both the FMUs and the firmware are below.

    .venv/bin/python build.py [--only NAME] [--kind python|c|all|firmware] [--if-stale]
"""

import sys
from pathlib import Path

from firmware.build import FirmwareBuildError
from firmware.build import build as build_ports
from fmus.build import BuildError
from fmus.build import main as build_main


def build_firmware(ports: list[str] | None) -> list[Path]:
    """The firmware's images of ``ports`` (None: every port); :class:`BuildError` on a
    failure."""
    try:
        return build_ports(ports)
    except FirmwareBuildError as exc:
        raise BuildError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    """``build.py``'s exit code: 0 when built (or up to date), 2 on bad input."""
    return build_main(argv, firmware=build_firmware)


if __name__ == "__main__":
    sys.exit(main())
