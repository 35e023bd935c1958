"""The C runtime binding: ``libdsm`` from Python through cffi (:mod:`dsmod.cruntime.binding`).

Importing it registers the engines ``"c"`` and ``"c-f32"`` of :func:`dsmod.reproduce`.
"""

from .binding import CController, CModel, CRuntime, CRuntimeError, load, reproduce_c

__all__ = ["CRuntime", "CModel", "CController", "CRuntimeError", "load", "reproduce_c"]
