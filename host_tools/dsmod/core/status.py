"""The runtime's status codes: ``dsm_status`` of ``firmware/include/dsm/dsm_types.h``, member for member.

Member names are the C enumerator names (``Status.DSM_E_CRC``, ``Status["DSM_E_CRC"]``, ``Status(6).name ==
"DSM_E_CRC"``), values the C values. tests/test_status.py holds this enum equal to the enum the C compiler
sees in the header and to the names the built library gives (``dsm_status_name``).
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["LoaderError", "Status", "status_name"]


class Status(IntEnum):
    """``dsm_status``: 0 is success; each failure has its own code."""

    DSM_OK = 0
    DSM_E_ARG = 1  # bad argument: NULL pointer, wrong count, out-of-range option
    DSM_E_MAGIC = 2  # blob: wrong magic
    DSM_E_VERSION = 3  # blob: unsupported format version
    DSM_E_REAL = 4  # blob: real size differs from the runtime's dsm_real
    DSM_E_SIZE = 5  # blob: truncated, or length field inconsistent
    DSM_E_CRC = 6  # blob: CRC-32 mismatch
    DSM_E_DIMENSION = 7  # blob: K, n or E over the compile-time maxima (or zero)
    DSM_E_FORMAT = 8  # blob: a field breaks a rule of docs/blob-format.md
    DSM_E_NONFINITE = 9  # a NaN or infinity: in the blob, or in a measurement or goal
    DSM_E_VARIANCE = 10  # blob: non-positive variance
    DSM_E_WEIGHTS = 11  # blob: priors do not sum to 1 (or one is <= 0)
    DSM_E_NOT_SPD = 12  # Cholesky: matrix not symmetric positive definite
    DSM_E_NOT_INIT = 13  # model or controller not initialised
    DSM_E_WORKSPACE = 14  # goal outside the reachable workspace (IK residual too large)
    DSM_E_OBSTACLE = 15  # goal inside an obstacle (a hand goal within an inflated obstacle)


def status_name(status: int) -> str:
    """The C name of ``status`` ("DSM_E_CRC"); ``"status N"`` for a number that is no dsm_status."""
    try:
        return Status(int(status)).name
    except ValueError:
        return f"status {int(status)}"


class LoaderError(ValueError):
    """A rule of the firmware's loader broken (the base of ``ModelError`` and ``BlobError``): ``code`` is the
    name of the dsm_status the loader gives (``"DSM_E_CRC"`` ...), ``message`` says what is wrong; every such
    error reads ``MESSAGE (CODE)``."""

    def __init__(self, code: str, message: str) -> None:
        if code not in Status.__members__:
            raise KeyError(code)
        super().__init__(f"{message} ({code})")
        self.code = code
        self.message = message

    @property
    def status(self) -> Status:
        """The dsm_status."""
        return Status[self.code]
