"""The encounter-suite file (``datasets/suite/suite.toml``; format in docs/suite_format.md).

A suite lists scenario files with a role (``tune``: thresholds may be chosen on it; ``judge``: held out)
and tags; optional ``[render]`` and ``[scene]`` overrides apply to every scenario; optional ``[[evaluation]]`` entries
name extra per-scenario evaluations (``module:function``) that ``vsaa benchmark`` calls.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from vsaa.scenario import Denoise

__all__ = ["RENDER_KEYS", "ROLES", "Suite", "SuiteItem", "load_suite"]

ROLES = ("tune", "judge")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _RenderKeys(_Model):
    """The scenario [render] keys the suite's [render] and each entry may set (None: not set). The two-pass
    ones (vsaa.scenario.RenderSpec, render/README.md) render the intruder's region at its own samples /
    denoiser over a cheaper whole frame."""

    samples: int | None = Field(None, ge=1, le=8192)
    denoise: Denoise | None = None
    strategy: Literal["single", "two_pass"] | None = None
    region_samples: int | None = Field(None, ge=1, le=8192)
    region_denoise: Denoise | None = None
    region_margin_px: float | None = Field(None, ge=0.0, le=512.0)


RENDER_KEYS = tuple(_RenderKeys.model_fields)


class _Render(_RenderKeys):
    resolution_scale: float = Field(1.0, gt=0.0, le=4.0)
    frame_count: int = Field(0, ge=0, le=1_000_000)


class _Scene(_Model):
    """World of every rendered scenario (geometry untouched: where, not how the aircraft fly)."""

    terrain: Literal["flightgear", "dem", "none"] | None = None
    location: str | None = Field(None, min_length=3, max_length=8, pattern=r"^[A-Za-z0-9]+$")
    origin_lat_deg: float | None = Field(None, ge=-90.0, le=90.0)
    origin_lon_deg: float | None = Field(None, ge=-180.0, le=180.0)


class _Scenario(_RenderKeys):
    # the inherited render keys are this entry's own, over the suite's [render] (e.g. terrain-backed
    # encounters at 16 spp, where 2-spp Monte Carlo noise, not the detector, is what limits detection)
    file: str
    role: str
    tags: list[str] = Field(default_factory=list)
    render: bool = True


class _Evaluation(_Model):
    name: str = Field(..., pattern=r"^[A-Za-z0-9._-]+$")
    entry: str = Field(..., pattern=r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")
    roles: list[str] = Field(default_factory=lambda: list(ROLES))


class _Suite(_Model):
    name: str = Field(..., pattern=r"^[A-Za-z0-9._-]+$")
    description: str = ""
    render: _Render = Field(default_factory=_Render)
    scene: _Scene = Field(default_factory=_Scene)
    scenario: list[_Scenario]
    evaluation: list[_Evaluation] = Field(default_factory=list)


@dataclass(frozen=True)
class SuiteItem:
    """One scenario of a suite as the benchmark and its evaluation hooks see it.

    Attributes
    ----------
    name : str
        The scenario's name (the dataset folder's name).
    role : str
        ``tune`` or ``judge``.
    kind : str
        ``encounter`` or ``flyover``.
    tags : tuple of str
    scenario_path : Path
        The scenario file as listed (before the suite's render overrides).
    dataset_dir : Path or None
        The rendered dataset (set by the benchmark).
    detections : dict
        Method -> detections CSV path (set by the benchmark).
    suite_name : str
    render : bool
        False: ``vsaa benchmark`` does not render it (a ground-truth-only scenario, or one left out of the
        render budget); it is scored when its dataset is already in ``DIR/datasets``, else listed as
        not measured.
    render_overrides : dict
        This entry's own :data:`RENDER_KEYS` (over the suite's ``[render]``); empty when it has none.
    """

    name: str
    role: str
    kind: str
    tags: tuple
    scenario_path: Path
    dataset_dir: Path | None = None
    detections: dict = field(default_factory=dict)
    suite_name: str = ""
    render: bool = True
    render_overrides: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    path: Path
    render: dict
    items: tuple
    evaluations: tuple
    scene: dict = field(default_factory=dict)

    def scenario(self, item: SuiteItem):
        """The item's scenario with the suite's ``[render]`` and ``[scene]`` overrides applied (validated).

        ``[scene]`` moves every scenario into one world (e.g. ``terrain = "flightgear"``, ``location``):
        the flight geometry stays as written, so ground-truth-only users (``vsaa track-benchmark``) see
        the same encounter. A location given by the suite replaces the scenario's own one. An entry's own
        :data:`RENDER_KEYS` win over the suite's ``[render]``."""
        from vsaa.scenario import load_scenario
        sc = load_scenario(item.scenario_path)
        r = {**{k: v for k, v in self.render.items() if v is not None}, **item.render_overrides}
        over = {}
        render = {k: r[k] for k in RENDER_KEYS if r.get(k) is not None}
        if render:
            over["render"] = render
        scene = {k: v for k, v in (self.scene or {}).items() if v is not None}
        if scene:
            if ("location" in scene or "origin_lat_deg" in scene
                    or scene.get("terrain", "flightgear") != "flightgear"):   # one way of saying where, not two
                scene = {"location": None, "origin_lat_deg": None, "origin_lon_deg": None, **scene}
            over["scene"] = scene
        if r.get("resolution_scale", 1.0) != 1.0:
            over["camera"] = {"scale": sc.camera.scale * float(r["resolution_scale"])}
        if r.get("frame_count"):
            over["frames"] = {"count": min(sc.frames.count, int(r["frame_count"]))}
        return sc.with_overrides(**over) if over else sc


def load_suite(path) -> Suite:
    """Load and validate a suite file (or a folder holding ``suite.toml``).

    Raises
    ------
    ValueError
        Naming the file, the key, the value and what is allowed.
    """
    from vsaa.scenario import load_scenario

    p = Path(path)
    if p.is_dir():
        p = p / "suite.toml"
    if not p.is_file():
        raise ValueError(f"SUITE: {str(path)!r} is not a suite file (nor a folder with suite.toml)")
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: not valid TOML: {exc}") from None
    try:
        s = _Suite.model_validate(raw)
    except ValidationError as exc:
        msgs = []
        for e in exc.errors():
            loc = ".".join(str(x) for x in e["loc"])
            what = "unknown key" if e["type"] == "extra_forbidden" else e["msg"]
            msgs.append(f"{loc}: {what} (value {e.get('input')!r})")
        raise ValueError(f"{p}: " + "; ".join(msgs)) from None
    items, names = [], set()
    for i, sc in enumerate(s.scenario):
        if sc.role not in ROLES:
            raise ValueError(f"{p}: scenario[{i}].role: {sc.role!r} is not allowed; expected one of {ROLES}")
        f = (p.parent / sc.file).resolve()
        scen = load_scenario(f)
        if scen.kind not in ("encounter", "flyover"):
            raise ValueError(f"{p}: scenario[{i}] ({sc.file}): kind {scen.kind!r} is not allowed; expected "
                             "encounter or flyover")
        if scen.name in names:
            raise ValueError(f"{p}: scenario[{i}] ({sc.file}): name {scen.name!r} is used twice; names must "
                             "be unique (they name the dataset folders)")
        names.add(scen.name)
        own = {k: getattr(sc, k) for k in RENDER_KEYS if getattr(sc, k) is not None}
        items.append(SuiteItem(scen.name, sc.role, scen.kind, tuple(sc.tags), f, suite_name=s.name,
                               render=sc.render, render_overrides=own))
    for e in s.evaluation:
        bad = [r for r in e.roles if r not in ROLES]
        if bad:
            raise ValueError(f"{p}: evaluation {e.name!r}: roles {bad} are not allowed; expected {ROLES}")
    suite = Suite(s.name, s.description, p, s.render.model_dump(), tuple(items),
                  tuple(e.model_dump() for e in s.evaluation), s.scene.model_dump())
    for i, it in enumerate(suite.items):   # the overrides must give valid scenarios (e.g. a place for 'msl')
        try:
            suite.scenario(it)
        except ValueError as exc:
            raise ValueError(f"{p}: scenario[{i}] ({it.scenario_path.name}) with the suite's [render]/[scene] "
                             f"overrides: {exc}") from None
    return suite
