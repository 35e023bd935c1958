"""dsmod: imitation by GMR-modulated dynamical systems (host tools and Python reference)."""

from .controller import Controller, ControllerError
from .demos import Demonstration, load_demos, save_demos_csv
from .export import BlobError, parse_blob, to_blob
from .gmr import GmrResult, GmrTables, gmr, gmr_tables, weights
from .model import Model
from .reproduce import Trajectory, reproduce
from .robot import Robot, load_robot
from .shape import generalised_path, shape_error
from .train import train, training_data

__all__ = ["GmrResult", "GmrTables", "Model", "Robot", "gmr", "gmr_tables", "load_robot", "weights"]
__all__ += ["Controller", "ControllerError", "Trajectory", "generalised_path", "reproduce", "shape_error"]
__all__ += ["Demonstration", "load_demos", "save_demos_csv", "train", "training_data"]
__all__ += ["BlobError", "parse_blob", "to_blob"]
__version__ = "0.1.0"
