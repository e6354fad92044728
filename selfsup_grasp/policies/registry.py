"""Policies by name, the same way on every command line and in every table file.

A policy spec reads `NAME[:TARGET][?OPTION=VALUE&...]`:

    random                                   the paper's random grasps (no blind fallback)
    cnn:runs/cnn0/model.pt                   the patch CNN's best (patch, angle)
    cnn:runs/cnn0/model.pt?rerank=1          ... re-ranked (section 4.F)
    cnn:runs/cnn0/model.pt?mode=dense        ... scored fully convolutionally (a shared head: over 18 turned crops)
    cnn-prior:runs/cnn0/model.pt             a stage-k trial: importance sampling on the prior
    heuristic                                the PCA-of-the-MOG-mask heuristic as a policy
    svm:runs/baselines                       HoG + linear SVMs (fitted by `selfsup-grasp baselines`)
    knn:runs/baselines?samples=200           HoG + kNN
    random-pose                              SE(3) random grasps, approach near vertical
    s4g:runs/s4g/model.pt?max_tilt=15        S4G's PointNet++ and Algorithm 1 (options: top, nms, beta, ...)
    s4g-oracle                               the analytic labeller's best frame on the complete scene (a ceiling)
    analytic-view                            S4G's labeller on the observed cloud alone (no net)
    gpd:runs/gpd12/model.pt                  a GPD- or PointNetGPD-style classifier over sampled candidates

TARGET is what the policy loads (a model file or a folder); OPTIONS are its keyword
arguments, each read as the type its policy declares (bool: 0/1/true/false/yes/no/on/off;
int; float; str), a wrong value a clear error. Entry points are "module:attribute" strings,
imported only when named, as Gymnasium registers envs. The learners' policies are registered
by the learners themselves (their `plugin.py`, found through entry points: `core.plugins`);
this module names none of them.
"""

from __future__ import annotations

import inspect
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qsl

from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.plugins import import_reference, load_plugins
from selfsup_grasp.policies.base import Policy


@dataclass(frozen=True)
class PolicyEntry:
    entry_point: str
    """'module:attribute' of a callable (target, **options) -> Policy, or (**options) -> Policy."""
    target: str
    """What TARGET names: 'none', 'model file', 'folder'."""
    summary: str


POLICIES: dict[str, PolicyEntry] = {
    "random": PolicyEntry("selfsup_grasp.policies.random_policy:RandomPlanarPolicy", "none",
                          "a foreground region at random, a point in it, an angle uniform in [0, pi)"),
    "random-pose": PolicyEntry("selfsup_grasp.policies.random_policy:RandomPosePolicy", "none",
                               "SE(3) random: a point on a foreground region, approach within 15 deg of vertical, "
                               "random yaw"),
}


def policies() -> dict[str, PolicyEntry]:
    """Every registered policy, the learners' included."""
    load_plugins()
    return POLICIES


def register(name: str, entry: PolicyEntry) -> None:
    """Add a policy under `name` (a new learner registers its own here)."""
    if name in POLICIES:
        raise ValueError(f"policy {name!r} is registered already")
    POLICIES[name] = entry


@dataclass(frozen=True)
class PolicySpec:
    """A policy spec `NAME[:TARGET][?OPTION=VALUE&...]`, read and checked once (`parse_spec`) at
    the command line or the table file, and carried as this value to every worker, picture and
    step: its options already their declared types. Printed, it is the text it was read from."""

    text: str
    name: str
    target: str | None
    """The model file or folder it loads (None: it loads nothing)."""
    options: tuple[tuple[str, object], ...]
    """The options as their declared types, in the order written."""

    def __str__(self) -> str:
        return self.text

    @property
    def target_kind(self) -> str:
        """What TARGET names: 'none', 'model file', 'folder'."""
        return policies()[self.name].target

    def check_target(self) -> "PolicySpec":
        """This spec, where the file or folder it loads is there (a clear error where not)."""
        if self.target is not None and not Path(self.target).exists():
            raise ConfigError(f"policy {self.text!r}: no such {self.target_kind} {self.target!r}")
        return self

    def build(self) -> Policy:
        """The policy it names, built with its options (named, as the spec writes it)."""
        factory = import_reference(policies()[self.name].entry_point)  # a worker process loads the plugins here
        self.check_target()
        try:
            policy = factory(self.target, **dict(self.options)) if self.target is not None else \
                factory(**dict(self.options))
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"policy {self.text!r}: {exc}") from None
        policy.name = self.text
        return policy


def parse_spec(spec: "str | PolicySpec") -> PolicySpec:
    """A policy spec read whole against the registry and its policy's signature: an unknown
    name, a missing or unwanted target, a malformed or unknown option, or a value of the wrong
    type is a ConfigError naming the spec (the file it loads is checked when it is built, or by
    `check_target`). A PolicySpec is returned as it is."""
    if isinstance(spec, PolicySpec):
        return spec
    head, _, query = spec.partition("?")
    name, _, target = head.partition(":")
    known = policies()
    if name not in known:
        raise ConfigError(f"policy {spec!r}: unknown policy {name!r} (known: {', '.join(sorted(known))})")
    written = dict(parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query)))
    entry = known[name]
    if entry.target == "none" and target:
        raise ConfigError(f"policy {spec!r}: {name!r} takes no target, got {target!r}")
    if entry.target != "none" and not target:
        raise ConfigError(f"policy {spec!r}: {name!r} needs a {entry.target} ({name}:PATH)")
    parameters = _options_of(import_reference(entry.entry_point))
    unknown = sorted(set(written) - set(parameters))
    if unknown:
        raise ConfigError(f"policy {spec!r}: unknown option {unknown[0]!r} (options of {name!r}: "
                          f"{', '.join(parameters) or 'none'})")
    options = tuple((key, _typed(spec, key, text, parameters[key].annotation)) for key, text in written.items())
    return PolicySpec(spec, name, target or None, options)


def make_policy(spec: "str | PolicySpec") -> Policy:
    """The policy a spec names (`parse_spec`, then `PolicySpec.build`)."""
    return parse_spec(spec).build()


def _options_of(factory: Callable[..., Policy]) -> dict[str, inspect.Parameter]:
    """The keyword options a policy factory takes (a `from_model(path, **options)` classmethod
    takes its class's)."""
    parameters = dict(_signature(factory).parameters)
    owner = getattr(factory, "__self__", None)
    if isinstance(owner, type) and any(p.kind is p.VAR_KEYWORD for p in parameters.values()):
        extra = {k: v for k, v in parameters.items() if v.kind is not v.VAR_KEYWORD}
        parameters = {**_signature(owner.__init__).parameters, **extra}
    return {p: v for p, v in parameters.items() if p not in ("self", "cls", "path", "net", "patch_px", "spec")
            and v.kind not in (v.VAR_KEYWORD, v.VAR_POSITIONAL)}


def _signature(factory: Callable) -> inspect.Signature:
    """The factory's signature with the annotations of its options evaluated (those that name
    a type its module imports only for checkers stay strings)."""
    signature = inspect.signature(factory)
    namespace = vars(inspect.getmodule(factory) or typing)

    def evaluated(annotation: object) -> object:
        if not isinstance(annotation, str):
            return annotation
        try:
            return eval(annotation, namespace)  # noqa: S307 - an annotation of our own code
        except Exception:  # noqa: BLE001 - a name imported under TYPE_CHECKING
            return annotation

    return signature.replace(parameters=[p.replace(annotation=evaluated(p.annotation))
                                         for p in signature.parameters.values()])


TRUE, FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


def _typed(spec: str, key: str, text: str, annotation: object) -> object:
    """An option's written value as the type its policy declares (`X | None` reads as X)."""
    kinds = [k for k in typing.get_args(annotation) if k is not type(None)] if typing.get_args(annotation) else [
        annotation]
    kind = kinds[0] if len(kinds) == 1 else str
    if kind is bool:
        if text.lower() in TRUE + FALSE:
            return text.lower() in TRUE
    elif kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    elif kind in (str, inspect.Parameter.empty):
        return text
    else:
        raise ConfigError(f"policy {spec!r}: option {key!r} is of type {kind!r}, which a spec cannot write")
    expected = "a switch (0/1/true/false/yes/no/on/off)" if kind is bool else f"an {kind.__name__}" if kind is int \
        else f"a {kind.__name__}"
    raise ConfigError(f"policy {spec!r}: option {key!r} = {text!r} is not {expected}")
