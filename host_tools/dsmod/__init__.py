"""dsmod: imitation by GMR-modulated dynamical systems (host tools and Python reference)."""

from .gmr import GmrResult, GmrTables, gmr, gmr_tables, weights
from .model import Model
from .robot import Robot, load_robot

__all__ = ["GmrResult", "GmrTables", "Model", "Robot", "gmr", "gmr_tables", "load_robot", "weights"]
__version__ = "0.1.0"
