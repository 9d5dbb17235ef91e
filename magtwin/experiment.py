"""Experiment files (TOML) for ``magtwin rehearse``: validated, with errors naming the key."""
from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from twin.assets import asset, scene_path
from twin.config import format_validation_error
from twin.textfiles import read_toml
from twin.errors import AssetError, ConfigError


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class ExperimentSection(_Strict):
    name: str = "paper rehearsal"
    seed: int = 7
    scene: str = "confocal"


class ToolSection(_Strict):
    file: str = ""


class BenchSection(_Strict):
    sensor_offset_mm: list[float] = Field(default_factory=lambda: [2.0, -1.2, 0.8], min_length=3, max_length=3)
    sensor_rotation_deg: list[float] = Field(default_factory=lambda: [0.0, 15.0, 3.0], min_length=3, max_length=3)
    polarization_error: float = Field(-0.03, ge=-0.5, le=0.5)


class NoiseSection(_Strict):
    hall_noise_mT: float = Field(0.1, ge=0)
    hall_lsb_mT: float = Field(0.13, ge=0)
    hall_samples: int = Field(16, ge=1, le=1000)
    odmr_counts: float = Field(2e4, gt=0)


class TargetsSection(_Strict):
    field_mT: float = Field(5.0, gt=0)
    step_deg: float = Field(30.0, gt=0, le=90)
    final_field_mT: float = Field(5.0, gt=0)


class NVSection(_Strict):
    D_GHz: float = Field(2.870, gt=0)
    Pi_MHz: float = Field(0.0, ge=0)
    axis: list[float] = Field(default_factory=list)

    @field_validator("axis")
    @classmethod
    def _three_or_none(cls, v):
        if v and len(v) != 3:
            raise ValueError("needs 3 numbers (or [] to draw it from the seed)")
        return v


class RobotSection(_Strict):
    connection: str = "sim"
    client: Literal["pyniryo", "pyniryo2"] = "pyniryo"


class HallSection(_Strict):
    connection: str = "sim"


class Experiment(_Strict):
    experiment: ExperimentSection = ExperimentSection()
    tool: ToolSection = ToolSection()
    bench: BenchSection = BenchSection()
    noise: NoiseSection = NoiseSection()
    targets: TargetsSection = TargetsSection()
    nv: NVSection = NVSection()
    robot: RobotSection = RobotSection()
    hall: HallSection = HallSection()


def load_experiment(path: Path | str | None = None, scene: str | None = None) -> Experiment:
    path = Path(path) if path else asset("experiments", "default.toml")
    data = read_toml(path, "experiment file")
    if scene:
        data.setdefault("experiment", {})["scene"] = scene
    try:
        exp = Experiment.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, str(path))) from None
    try:
        scene_path(exp.experiment.scene)
    except AssetError as err:
        raise ConfigError(f"{path}: experiment.scene: {err}") from None
    if exp.tool.file and not Path(exp.tool.file).is_file():
        raise ConfigError(f"{path}: tool.file: {exp.tool.file} does not exist")
    return exp
