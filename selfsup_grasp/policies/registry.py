"""Policies by name, the same way on every command line and in every table file.

A policy spec reads `NAME[:TARGET][?OPTION=VALUE&...]`:

    random                                   the paper's random grasps (no blind fallback)
    cnn:runs/cnn0/model.pt                   the patch CNN's best (patch, angle)
    cnn:runs/cnn0/model.pt?rerank=1          ... re-ranked (section 4.F)
    cnn:runs/cnn0/model.pt?mode=dense        ... scored fully convolutionally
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
arguments (integers, floats, and 0/1/true/false for switches). Entry points are
"module:attribute" strings, imported only when named, as Gymnasium registers envs: this
module imports no learner.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from urllib.parse import parse_qsl

from selfsup_grasp.core.config import ConfigError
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
    "cnn": PolicyEntry("selfsup_grasp.learners.pinto_gupta.policy:CnnPolicy.from_model", "model file",
                       "the patch CNN's best (patch, angle) in the reachable ROI"),
    "cnn-prior": PolicyEntry("selfsup_grasp.learners.pinto_gupta.policy:PriorSamplingPolicy.from_model",
                             "model file", "a stage-k trial: (patch, angle) drawn in proportion to the CNN's prior"),
    "svm": PolicyEntry("selfsup_grasp.learners.pinto_gupta.baselines:SvmPolicy", "folder",
                       "HoG + 18 linear SVMs scoring 800 patches x 18 angles (a `baselines --out` folder)"),
    "knn": PolicyEntry("selfsup_grasp.learners.pinto_gupta.baselines:KnnPolicy", "folder",
                       "HoG + kNN within the angle class, scoring 800 patches x 18 angles"),
    "random-pose": PolicyEntry("selfsup_grasp.policies.random_policy:RandomPosePolicy", "none",
                               "SE(3) random: a point on a foreground region, approach within 15 deg of vertical, "
                               "random yaw"),
    "s4g": PolicyEntry("selfsup_grasp.learners.s4g.policy:S4GPolicy.from_model", "model file",
                       "S4G: PointNet++ grasps on the view cloud, Algorithm 1 (sort, collision check, NMS, sample)"),
    "s4g-oracle": PolicyEntry("selfsup_grasp.learners.s4g.policy:OraclePolicy", "none",
                              "privileged ceiling: the analytic labeller's best frame on the complete scene"),
    "analytic-view": PolicyEntry("selfsup_grasp.learners.s4g.policy:AnalyticViewPolicy", "none",
                                 "S4G's labeller on the observed cloud only (normals from the view): no net"),
    "gpd": PolicyEntry("selfsup_grasp.learners.gpd.policy:CandidatePolicy.from_model", "model file",
                       "GPD / PointNetGPD style: candidates on the view cloud, the classifier's best (3 or 12 "
                       "channel images, or points)"),
    "heuristic": PolicyEntry("selfsup_grasp.learners.pinto_gupta.baselines:HeuristicPolicy", "none",
                             "grasp across the smallest width (PCA) of a holdable foreground region"),
}


def register(name: str, entry: PolicyEntry) -> None:
    """Add a policy under `name` (a new learner registers its own here)."""
    if name in POLICIES:
        raise ValueError(f"policy {name!r} is registered already")
    POLICIES[name] = entry


def parse_spec(spec: str) -> tuple[str, str | None, dict[str, object]]:
    """(name, target or None, options) of a policy spec."""
    head, _, query = spec.partition("?")
    name, _, target = head.partition(":")
    if name not in POLICIES:
        raise ConfigError(f"policy {spec!r}: unknown policy {name!r} (known: {', '.join(sorted(POLICIES))})")
    options = {}
    for key, value in parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query)):
        options[key] = _value(value)
    entry = POLICIES[name]
    if entry.target == "none" and target:
        raise ConfigError(f"policy {spec!r}: {name!r} takes no target, got {target!r}")
    if entry.target != "none" and not target:
        raise ConfigError(f"policy {spec!r}: {name!r} needs a {entry.target} ({name}:PATH)")
    return name, target or None, options


def make_policy(spec: str) -> Policy:
    """The policy a spec names, built with its options; a clear error for an unknown option."""
    name, target, options = parse_spec(spec)
    factory = _load(POLICIES[name].entry_point)
    parameters = inspect.signature(factory).parameters
    owner = getattr(factory, "__self__", None)
    if isinstance(owner, type) and any(p.kind is p.VAR_KEYWORD for p in parameters.values()):
        parameters = inspect.signature(owner.__init__).parameters  # a from_model(path, **options)
    known = [p for p, v in parameters.items() if p not in ("self", "path", "net", "patch_px", "spec")
             and v.kind not in (v.VAR_KEYWORD, v.VAR_POSITIONAL)]
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ConfigError(f"policy {spec!r}: unknown option {unknown[0]!r} (options of {name!r}: "
                          f"{', '.join(known) or 'none'})")
    try:
        policy = factory(target, **options) if target is not None else factory(**options)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"policy {spec!r}: {exc}") from None
    policy.name = spec
    return policy


def _load(entry_point: str) -> Callable[..., Policy]:
    module, _, attribute = entry_point.partition(":")
    obj = importlib.import_module(module)
    for part in attribute.split("."):
        obj = getattr(obj, part)
    return obj


def _value(text: str) -> object:
    lowered = text.lower()
    if lowered in ("true", "yes", "on"):
        return True
    if lowered in ("false", "no", "off"):
        return False
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text
