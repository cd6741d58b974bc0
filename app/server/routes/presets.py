"""``/api/presets``: the learner presets a run can start with, and which one the dashboard
preselects and why (``app.learner.config.DEFAULT_PRESET``)."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from app.learner.config import DEFAULT_PRESET, DEFAULT_PRESET_REASON, PRESETS

router = APIRouter(prefix="/api", tags=["runs"])


class PresetOut(BaseModel):
    name: str
    description: str
    overrides: dict
    default: bool


class PresetsOut(BaseModel):
    presets: list[PresetOut]
    default: str
    default_reason: str


@router.get("/presets", response_model=PresetsOut)
def presets() -> PresetsOut:
    return PresetsOut(
        presets=[
            PresetOut(
                name=p.name,
                description=p.description,
                overrides=p.overrides,
                default=p.name == DEFAULT_PRESET,
            )
            for p in PRESETS.values()
        ],
        default=DEFAULT_PRESET,
        default_reason=DEFAULT_PRESET_REASON,
    )
