"""The recovery benchmark v1's rules, read from ``benchmark.yaml``.

``benchmark_rules()`` returns a :class:`BenchmarkRules`: how success is judged (settling), when
a touch is a re-contact, what obstacles are made of (ISO/TS 15066 body regions and objects:
stiffness and force limits), the approach-speed range and the difficulty levels. Errors name
the file and the key (:class:`~touchloc.meshes.robot.RobotSpecError`).
"""

from __future__ import annotations

from dataclasses import dataclass

from touchloc.meshes.robot import RobotSpecError, _read_yaml, _Reader, mesh_root


@dataclass(frozen=True)
class Region:
    """A human body region as an obstacle: contact ``stiffness`` N/m, quasi-static ``force``
    limit N (ISO/TS 15066 Annex A)."""

    stiffness: float
    force: float


@dataclass(frozen=True)
class Difficulty:
    """One difficulty level: obstacle ``size`` (min, max) m or None (the robot's), the
    ``elongation`` range of one dimension, start/goal ``clearance`` m or None (the robot's),
    the placement range ``s_hit`` (path fraction), and the ``sensor`` preset or None."""

    size: tuple[float, float] | None
    elongation: tuple[float, float]
    clearance: float | None
    s_hit: tuple[float, float]
    sensor: str | None


@dataclass(frozen=True)
class Retreat:
    """The retreat task (``touchloc/<Robot>Retreat-v1``): success is a true ``clearance`` m
    from the obstacle within ``max_episode_steps`` control steps of the detection, with no
    re-contact and no damage."""

    clearance: float
    max_episode_steps: int


@dataclass(frozen=True)
class BenchmarkRules:
    """Everything ``benchmark.yaml`` sets (units: s, rad/s, N, N/m, kg)."""

    settle_speed: float
    settle_time: float
    separation_time: float
    human_share: float
    transient_factor: float
    transient_time: float
    damping_ratio: tuple[float, float]
    damping_mass: float
    regions: dict[str, Region]
    object_stiffness: tuple[float, float]
    speed_scale: tuple[float, float]
    difficulty: dict[str, Difficulty]
    retreat: Retreat


_RULES: BenchmarkRules | None = None


def _difficulty(r: _Reader) -> Difficulty:
    size = r.range("size", None) if r.get("size", None) is not None else None
    clearance = r.get("clearance", None)
    if clearance is not None:
        clearance = r.number("clearance", nonneg=True)
    s_hit = r.range("s_hit")
    if s_hit[1] >= 1.0:
        r.fail("s_hit", f"must lie in (0, 1), got {list(s_hit)}")
    sensor = r.get("sensor", None)
    if sensor is not None:
        sensor = r.text("sensor")
    d = Difficulty(size=size, elongation=r.range("elongation"), clearance=clearance,
                   s_hit=s_hit, sensor=sensor)
    if d.elongation[0] < 1.0:
        r.fail("elongation", f"factors must be >= 1, got {list(d.elongation)}")
    r.done()
    return d


def parse_rules(data: object, file: str = "<dict>") -> BenchmarkRules:
    """:class:`BenchmarkRules` from a ``benchmark.yaml`` mapping."""
    r = _Reader(data, file)
    s = r.sub("success", required=True)
    settle_speed = s.number("settle_speed", positive=True)
    settle_time = s.number("settle_time", nonneg=True)
    s.done()
    separation_time = r.number("separation_time", nonneg=True)
    c = r.sub("contact", required=True)
    human_share = c.number("human_share", nonneg=True)
    if human_share > 1.0:
        c.fail("human_share", f"must be a probability in [0, 1], got {human_share}")
    transient_factor = c.number("transient_factor", positive=True)
    transient_time = c.number("transient_time", nonneg=True)
    damping_ratio = c.range("damping_ratio")
    damping_mass = c.number("damping_mass", positive=True)
    rg = c.sub("regions", required=True)
    regions = {}
    for name in list(rg.data):
        e = rg.sub(name)
        regions[str(name)] = Region(stiffness=e.number("stiffness", positive=True),
                                    force=e.number("force", positive=True))
        e.done()
    if not regions and human_share > 0:
        c.fail("regions", "must list at least one body region when human_share > 0")
    rg.done()
    object_stiffness = c.range("object_stiffness")
    c.done()
    speed_scale = r.range("speed_scale")
    dd = r.sub("difficulty", required=True)
    difficulty = {str(k): _difficulty(dd.sub(k)) for k in list(dd.data)}
    if "nominal" not in difficulty:
        dd.fail("nominal", "missing (required level)")
    dd.done()
    rt = r.sub("retreat", required=True)
    retreat = Retreat(clearance=rt.number("clearance", positive=True),
                      max_episode_steps=rt.integer("max_episode_steps", minimum=1))
    rt.done()
    r.done()
    return BenchmarkRules(
        settle_speed=settle_speed, settle_time=settle_time, separation_time=separation_time,
        human_share=human_share, transient_factor=transient_factor,
        transient_time=transient_time, damping_ratio=damping_ratio, damping_mass=damping_mass,
        regions=regions, object_stiffness=object_stiffness, speed_scale=speed_scale,
        difficulty=difficulty, retreat=retreat,
    )


def benchmark_rules() -> BenchmarkRules:
    """The shipped ``benchmark.yaml`` (read once per process)."""
    global _RULES
    if _RULES is None:
        path = mesh_root() / "benchmark.yaml"
        data = _read_yaml(path)
        if not isinstance(data, dict):
            raise RobotSpecError(f"{path}: must be a mapping of benchmark settings")
        _RULES = parse_rules(data, str(path))
    return _RULES
