"""magtwin's twin: the Ned2 + magnet-tool model, the field at the sensor, collision checking."""
from twin.collision import CollisionChecker, CollisionReport, Contact
from twin.config import load_tool, parse_tool
from twin.errors import AssetError, ConfigError, MagnetSpecError, MagtwinError, PayloadError
from twin.field import ToolField, dipole_field, dipole_moment_for_field
from twin.magnet import GRADES_T, HolderSpec, MagnetSpec, ToolSpec
from twin.model import Assembly, build_model
from twin.setup import SensorPose, Setup
from twin.twin import Twin, TwinState

__all__ = [
    "AssetError", "Assembly", "CollisionChecker", "CollisionReport", "ConfigError", "Contact", "GRADES_T",
    "HolderSpec", "MagnetSpec", "MagnetSpecError", "MagtwinError", "PayloadError", "SensorPose", "Setup",
    "ToolField", "ToolSpec", "Twin", "TwinState", "build_model", "dipole_field", "dipole_moment_for_field",
    "load_tool", "parse_tool",
]
