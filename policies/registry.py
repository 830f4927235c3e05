"""Which policy a name means (docs/policies.md, "Writing a policy"): resolved lazily, so that naming a policy imports
its module and nothing else.

A policy spec is ``NAME[:key=value...]`` where ``NAME`` is
- a built-in name (``BUILTIN``: ``oracle``, ``baseline``, ``qmdp``, ``reach``, ``pomdp``),
- a name registered in this process (``register``),
- a name another installed package declares in the entry-point group ``occ_cosim.policies``
  (``[project.entry-points."occ_cosim.policies"] mine = "my_pkg.my_module:MyPolicy"``), or
- ``package.module:Class``, any importable module (installed, or on ``PYTHONPATH``).

The spec, not the class, is what a batch hands its worker processes and Ray tasks: each resolves it again, so a
policy named by module or entry point runs wherever its module imports.
"""

from __future__ import annotations

import functools
import importlib
from importlib.metadata import entry_points

from policies.base import SpeedPolicy

ENTRY_POINT_GROUP = "occ_cosim.policies"
BUILTIN: dict[str, str] = {
    "oracle": "policies.oracle:OraclePolicy",
    "baseline": "policies.baseline:BaselinePolicy",
    "qmdp": "policies.study_qmdp:QmdpPolicy",
    "reach": "policies.reach:ReachPolicy",
    "pomdp": "policies.learned:PomdpPolicy",
}
# Names added in this process: a "module:Class" target or the class itself (in-process only: a worker process that
# did not run the registration cannot resolve it; name the policy as module:Class to reach workers).
REGISTERED: dict[str, str | type] = {}


def register(name: str, target: str | type) -> None:
    """Name a policy in this process (``target``: a ``SpeedPolicy`` subclass or ``"module:Class"``)."""
    if not name.isidentifier() or name in BUILTIN:
        raise ValueError(f"policy name must be an identifier and not a built-in name (got {name!r})")
    REGISTERED[name] = target


@functools.lru_cache(maxsize=1)
def _entry_points() -> dict[str, str]:
    """The installed packages' policy names, read once per process (a batch worker asks at every episode)."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def policy_names() -> list[str]:
    """Every policy a plain name can mean here: built in, registered, or declared by an installed package."""
    return list(dict.fromkeys([*BUILTIN, *REGISTERED, *_entry_points()]))


def _target(name: str) -> str | type | None:
    if name in REGISTERED:
        return REGISTERED[name]
    if name in BUILTIN:
        return BUILTIN[name]
    return _entry_points().get(name)


def _import_class(ref: str) -> type:
    module_name, _, class_name = ref.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"policy {ref!r}: cannot import module {module_name!r} ({type(exc).__name__}: {exc}; "
                         "is it installed or on PYTHONPATH?)") from None
    cls = module
    for part in class_name.split("."):  # Class, or Outer.Inner
        cls = getattr(cls, part, None)
        if cls is None:
            raise ValueError(f"policy {ref!r}: module {module_name!r} has no {class_name!r}")
    return cls


def policy_class(name: str) -> type[SpeedPolicy]:
    """The class a policy name (or ``module:Class`` reference) means; a one-line ValueError when it means none."""
    target = _target(name)
    if target is None and ":" in name:
        target = name
    if target is None:
        raise ValueError(f"policy must be one of {', '.join(policy_names())}, or package.module:Class "
                         f"(got {name!r})")
    cls = _import_class(target) if isinstance(target, str) else target
    if not (isinstance(cls, type) and issubclass(cls, SpeedPolicy)) or cls is SpeedPolicy:
        raise ValueError(f"policy {name!r}: {cls!r} is not a policy (name a subclass of policies.base.SpeedPolicy)")
    return cls


def split_spec(spec: str) -> tuple[str, list[str]]:
    """``NAME[:key=value...]`` -> (NAME, the key=value parts). NAME is one token, or two (``module:Class``) when the
    first is no known name and the second is an identifier rather than a setting."""
    tokens = spec.strip().split(":")
    if _target(tokens[0]) is None and len(tokens) >= 2 and all(p.isidentifier() for p in tokens[1].split(".")):
        return f"{tokens[0]}:{tokens[1]}", tokens[2:]
    return tokens[0], tokens[1:]


def make_policy(name: str, **settings) -> SpeedPolicy:
    return policy_class(name).from_settings(**settings)


def over_defaults(name: str, settings: dict, defaults: dict) -> dict:
    """Policy ``name``'s settings: ``settings`` (its spec's) over ``defaults`` (its site's, ``Site.policy_settings``),
    each default read as the setting's type (the policy checks the whole when it is built); a default the policy
    does not take is a ValueError naming it."""
    allowed = policy_class(name).settings if defaults else {}
    out = {}
    for key, value in defaults.items():
        if key not in allowed:
            raise ValueError(f"site policy_settings.{name}: unknown setting {key!r} "
                             f"(allowed: {', '.join(sorted(allowed))})")
        out[key] = allowed[key](value)
    return {**out, **settings}


def parse_policy_spec(spec: str) -> tuple[str, dict, dict]:
    """``NAME[:key=value[:key=value...]]`` -> (NAME, the policy's settings, loop settings).

    Keys: ``count`` (whole, road, ego_lane: which unobservable count the policy sees; a loop setting) for any
    policy, and those the policy class declares in ``settings`` (each with the type its value is read as):
    ``count_max``, ``n_bins`` for the baseline; ``kinematics`` and any CrosswalkPomdpParams field for QMDP; any
    ReachParams field for reach. Examples: ``baseline:count_max=6000``, ``qmdp:kinematics=measured:p_cross=0.001``,
    ``baseline:count=ego_lane``, ``my_pkg.policies:Cautious:margin_m=2``.
    """
    name, pairs = split_spec(spec)
    cls = policy_class(name)
    allowed = cls.settings
    settings, loop = {}, {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise ValueError(f"policy {spec!r}: settings are key=value (got {pair!r})")
        if key == "count":
            loop["count"] = value
        elif key in allowed:
            try:
                settings[key] = allowed[key](value)
            except ValueError:
                raise ValueError(f"policy {spec!r}: {key} must be a {allowed[key].__name__} (got {value!r})") from None
        else:
            keys = sorted(set(allowed) | {"count"})
            raise ValueError(f"policy {spec!r}: unknown setting {key!r} (allowed: {', '.join(keys)})")
    cls.validate(**settings)
    return name, settings, loop
