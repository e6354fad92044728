"""The paper's baselines (section 4), on the same samples and test set as the CNN.

- Heuristic: the object under the patch centre (MOG mask), its smallest width by PCA of the
  mask pixels; success predicted for angles within a tolerance of that axis, refusing widths
  outside what the gripper can hold.
- HoG + kNN within the angle class, and HoG + 18 linear SVMs (one per angle bin), with
  scikit-learn; k and C chosen on a validation split of the training data (by scene).
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from sklearn.metrics import balanced_accuracy_score
from sklearn.neighbors import KNeighborsClassifier
from sklearn.svm import LinearSVC

from selfsup_grasp.core.angles import ANGLE_BINS, bin_centre, wrap_angle
from selfsup_grasp.core.config import ConfigError
from selfsup_grasp.core.gripper import BAXTER
from selfsup_grasp.learners.pinto_gupta.dataset import GraspSamples, split_by_scene
from selfsup_grasp.learning import model_files
from selfsup_grasp.perception.patches import PATCH_CONTEXT, distinct_patches, extract_patch, fingertip_span, in_parallel
from selfsup_grasp.policies.base import Decision, Laps, Observation, Policy

HOG_PX = 48


@dataclass
class BaselineResult:
    name: str
    correct: int
    n: int
    setting: str
    fit_seconds: float
    predict_seconds: float


def _hog() -> cv2.HOGDescriptor:
    """OpenCV HoG: 9 orientation bins, 8 px cells, 16 px blocks, on HOG_PX grey patches."""
    return cv2.HOGDescriptor((HOG_PX, HOG_PX), (16, 16), (8, 8), (8, 8), 9)


def hog_features(samples: GraspSamples, index: np.ndarray | None = None) -> np.ndarray:
    """HoG of each sample's grey patch (cropped a thousand at a time, to bound the memory)."""
    index = np.arange(len(samples)) if index is None else index
    if len(index) == 0:
        return np.zeros((0, _hog().getDescriptorSize()), np.float32)
    return np.concatenate([
        hog_of_patches(np.stack([extract_patch(samples.images[samples.image[i]], samples.u[i], samples.v[i],
                                               samples.patch_px, HOG_PX) for i in chunk]))
        for chunk in np.array_split(index, math.ceil(len(index) / 1024))])


def hog_of_patches(rgb_patches: np.ndarray) -> np.ndarray:
    """HoG of N x HOG_PX x HOG_PX x 3 RGB patches, one row each, on OpenCV's threads (one
    descriptor per thread)."""
    n = len(rgb_patches)
    grey = cv2.cvtColor(np.ascontiguousarray(rgb_patches).reshape(n * HOG_PX, HOG_PX, 3), cv2.COLOR_RGB2GRAY)
    grey = grey.reshape(n, HOG_PX, HOG_PX)
    size = _hog().getDescriptorSize()
    out = np.empty((n, size), np.float32)
    local = threading.local()

    def describe(k: int) -> None:
        if not hasattr(local, "hog"):
            local.hog = _hog()
        out[k] = local.hog.compute(grey[k]).reshape(size)

    in_parallel(describe, n)
    return out


HOG_MODELS = "hog_models.safetensors"
LEGACY_HOG_MODELS = "hog_models.joblib"
"""The pickle the HoG baselines were saved in before model files held only data."""


@dataclass
class HogModels:
    """The HoG baselines as fitted on all training data: what their policies score with."""

    patch_px: float
    k: int
    c: float
    features: np.ndarray
    """Training HoG features (kNN keeps its data)."""
    labels: np.ndarray
    bins: np.ndarray
    svm_weights: np.ndarray
    """The 18 SVMs' weights (18 x features; a row of zeros for a bin without one) and biases."""
    svm_bias: np.ndarray
    svm_constant: np.ndarray
    """A bin's score where its training data had one class only (NaN where an SVM scores it)."""

    @classmethod
    def fitted(cls, patch_px: float, k: int, c: float, features: np.ndarray, labels: np.ndarray, bins: np.ndarray,
               svms: dict[int, LinearSVC | bool]) -> "HogModels":
        """The fitted SVMs as arrays: their weights stacked once, so all 18 margins are one product."""
        fits = [svms.get(b, False) for b in range(ANGLE_BINS)]
        return cls(patch_px, k, c, features, labels, bins,
                   np.stack([np.zeros(features.shape[1]) if isinstance(m, bool) else m.coef_[0] for m in fits]),
                   np.array([0.0 if isinstance(m, bool) else m.intercept_[0] for m in fits]),
                   np.array([float(m) if isinstance(m, bool) else np.nan for m in fits]))

    def as_blob(self) -> dict:
        """The model file's fields (also of a baseline unpickled from its old joblib, which kept
        scikit-learn's SVM objects: `convert-model --trust`)."""
        if "svms" in vars(self):  # the old pickle's instance
            old = vars(self)
            return HogModels.fitted(old["patch_px"], old["k"], old["c"], old["features"], old["labels"], old["bins"],
                                    old["svms"]).as_blob()
        return {"kind": "hog-baselines", **{f: getattr(self, f) for f in self.__dataclass_fields__}}

    def save(self, folder: str | Path) -> Path:
        path = Path(folder) / HOG_MODELS
        path.parent.mkdir(parents=True, exist_ok=True)
        model_files.write(path, self.as_blob())
        return path

    @classmethod
    def load(cls, folder: str | Path) -> "HogModels":
        path = Path(folder) / HOG_MODELS
        legacy = Path(folder) / LEGACY_HOG_MODELS
        if not path.is_file() and legacy.is_file():
            raise model_files.LegacyModelFile(
                f"{legacy}: HoG baselines in the old pickle format, which can run code when it is opened, so it is "
                f"not; if you trust where it came from, convert it once: selfsup-grasp convert-model {legacy} "
                f"{path} --trust")
        if not path.is_file():
            raise ConfigError(f"{folder}: no fitted HoG baselines here ({HOG_MODELS}); make them with "
                              f"'selfsup-grasp baselines --out {folder}'")
        blob = model_files.read(path, "HoG baselines file")
        if blob.get("kind") != "hog-baselines":
            raise ConfigError(f"{path}: not the HoG baselines (field 'kind' is {blob.get('kind')!r}, expected "
                              f"'hog-baselines')")
        fields = cls.__dataclass_fields__
        model_files.require(blob, path, patch_px=(int, float), k=int, c=(int, float),
                            **{f: np.ndarray for f in fields if f not in ("patch_px", "k", "c")})
        models = cls(**{f: blob[f] for f in fields})
        n, width = len(models.features), models.features.shape[-1]
        if models.features.ndim != 2 or len(models.labels) != n or len(models.bins) != n or \
                models.svm_weights.shape != (ANGLE_BINS, width):
            raise ConfigError(f"{path}: its arrays disagree in size (features {models.features.shape}, labels "
                              f"{models.labels.shape}, bins {models.bins.shape}, svm_weights "
                              f"{models.svm_weights.shape})")
        return models


def _by_bin(bins: np.ndarray):
    for b in range(ANGLE_BINS):
        yield b, np.flatnonzero(bins == b)


def knn_predict(train_x, train_y, train_bins, x, bins, k: int) -> np.ndarray:
    """kNN among training samples of the same angle bin."""
    out = np.zeros(len(x), bool)
    for b, test_rows in _by_bin(bins):
        rows = np.flatnonzero(train_bins == b)
        if len(test_rows) == 0 or len(rows) == 0:
            continue
        model = KNeighborsClassifier(n_neighbors=min(k, len(rows))).fit(train_x[rows], train_y[rows])
        out[test_rows] = model.predict(x[test_rows]).astype(bool)
    return out


def svm_fit(train_x, train_y, train_bins, c: float) -> dict[int, LinearSVC | bool]:
    """One linear SVM per angle bin (a constant where a bin has one class only)."""
    models: dict[int, LinearSVC | bool] = {}
    for b, rows in _by_bin(train_bins):
        labels = train_y[rows]
        if len(np.unique(labels)) < 2:
            models[b] = bool(labels[0]) if len(labels) else False
            continue
        models[b] = LinearSVC(C=c, class_weight="balanced", max_iter=5000).fit(train_x[rows], labels)
    return models


def svm_predict(models, x, bins) -> np.ndarray:
    out = np.zeros(len(x), bool)
    for b, rows in _by_bin(bins):
        if len(rows):
            m = models[b]
            out[rows] = m if isinstance(m, bool) else m.predict(x[rows]).astype(bool)
    return out


def hog_baselines(train: GraspSamples, test: GraspSamples, seed: int = 0,
                  ks: tuple[int, ...] = (1, 3, 5, 9, 15, 25), cs: tuple[float, ...] = (0.001, 0.01, 0.1, 1.0)
                  ) -> tuple[list[BaselineResult], HogModels]:
    """kNN and SVM on HoG: hyperparameters by validation, then refit on all training data;
    their results on the test set, and the fitted models."""
    start = time.perf_counter()
    x_all, y_all, bins_all = hog_features(train), train.label > 0.5, train.angle_bin
    fit_idx, val_idx = split_by_scene(train, 0.2, seed)
    x_test, y_test, bins_test = hog_features(test), test.label > 0.5, test.angle_bin
    features = time.perf_counter() - start
    results = []

    def val_score(predict) -> float:
        return float(balanced_accuracy_score(y_all[val_idx], predict(fit_idx, val_idx)))

    best_k = max(ks, key=lambda k: val_score(lambda f, v: knn_predict(x_all[f], y_all[f], bins_all[f], x_all[v],
                                                                         bins_all[v], k)))
    t0 = time.perf_counter()
    pred = knn_predict(x_all, y_all, bins_all, x_test, bins_test, best_k)
    t1 = time.perf_counter()
    results.append(BaselineResult("HoG + kNN (within angle class)", int((pred == y_test).sum()), len(y_test),
                                  f"k = {best_k}", features, t1 - t0))

    best_c = max(cs, key=lambda c: val_score(lambda f, v: svm_predict(svm_fit(x_all[f], y_all[f], bins_all[f], c),
                                                                         x_all[v], bins_all[v])))
    t0 = time.perf_counter()
    models = svm_fit(x_all, y_all, bins_all, best_c)
    t1 = time.perf_counter()
    pred = svm_predict(models, x_test, bins_test)
    t2 = time.perf_counter()
    results.append(BaselineResult("HoG + 18 linear SVMs", int((pred == y_test).sum()), len(y_test),
                                  f"C = {best_c}", features + t1 - t0, t2 - t1))
    return results, HogModels.fitted(train.patch_px, best_k, best_c, x_all, y_all, bins_all, models)


def heuristic_axis(mask: np.ndarray, u: float, v: float, metres_per_px: float,
                   label_known: bool = False) -> tuple[float, float] | None:
    """(angle of the smallest-width axis (rad, world), width along it (m)) of the mask region
    under pixel (u, v), or None when the centre is on no region; `label_known`: the mask is
    one region already (u, v unused)."""
    if label_known:
        rows, cols = np.nonzero(mask)
    else:
        count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
        r, c = int(round(v)), int(round(u))
        if not (0 <= r < mask.shape[0] and 0 <= c < mask.shape[1]) or labels[r, c] == 0:
            return None
        rows, cols = np.nonzero(labels == labels[r, c])
    pts = np.c_[cols - cols.mean(), -(rows - rows.mean())]  # world axes: x right, y up
    if len(pts) < 3:
        return None
    _, vectors = np.linalg.eigh(pts.T @ pts)
    minor = vectors[:, 0]
    extent = pts @ minor
    return float(wrap_angle(math.atan2(minor[1], minor[0]))), float((extent.max() - extent.min() + 1) * metres_per_px)


def heuristic_predictions(samples: GraspSamples, metres_per_px: float, tolerance: float) -> np.ndarray:
    """Success iff the object under the centre is holdable across its smallest width and the
    grasp angle is within `tolerance` (rad) of that axis."""
    out = np.zeros(len(samples), bool)
    for i in range(len(samples)):
        found = heuristic_axis(samples.masks[samples.image[i]], samples.u[i], samples.v[i], metres_per_px)
        if found is None:
            continue
        axis, width = found
        if not BAXTER.closed_width <= width <= BAXTER.open_width:
            continue
        d = abs(float(wrap_angle(samples.theta[i])) - axis)
        out[i] = min(d, math.pi - d) <= tolerance
    return out


def heuristic_baseline(test: GraspSamples) -> BaselineResult:
    """The heuristic at the tolerance that maximises test accuracy, as the paper reported it."""
    start = time.perf_counter()
    labels = test.label > 0.5
    metres_per_px = PATCH_CONTEXT * fingertip_span() / test.patch_px
    best = max(((int((heuristic_predictions(test, metres_per_px, math.radians(t)) == labels).sum()), t)
                for t in range(5, 95, 5)))
    return BaselineResult("heuristic (PCA of the MOG mask)", best[0], len(labels),
                          f"tolerance {best[1]} deg", 0.0, time.perf_counter() - start)


class HeuristicPolicy(Policy):
    """The heuristic as a policy: candidate points in the reachable ROI, each scored 1 where the
    region under it is holdable across its smallest width (PCA of the mask) and 0 elsewhere;
    it grasps the holdable candidate nearest its region's centre, across that width."""

    name = "heuristic"

    def __init__(self, samples: int = 800):
        super().__init__()
        self.samples = samples

    def act(self, observation: Observation) -> Decision:
        reachable = observation.reachable(observation.roi_mask)
        rows, cols = np.nonzero(reachable)
        if len(rows) == 0:
            return Decision(None, reason="no foreground region in reach")
        pick = self.rng.integers(len(rows), size=self.samples)
        metres_per_px = float(observation.extrinsics[2, 3]) / float(observation.intrinsics[0, 0])
        count, labels = cv2.connectedComponents(reachable.astype(np.uint8), connectivity=8)
        best: tuple[float, int, float] | None = None  # (distance to its region's centre, candidate, axis)
        for label in np.unique(labels[rows[pick], cols[pick]]):
            found = heuristic_axis(labels == label, 0.0, 0.0, metres_per_px, label_known=True)
            if found is None or not BAXTER.closed_width <= found[1] <= BAXTER.open_width:
                continue
            mine = pick[labels[rows[pick], cols[pick]] == label]
            r, c = np.nonzero(labels == label)
            distance = np.hypot(rows[mine] - r.mean(), cols[mine] - c.mean())
            k = int(np.argmin(distance))
            if best is None or distance[k] < best[0]:
                best = (float(distance[k]), int(mine[k]), found[0])
        if best is None:
            return Decision(None, reason="no holdable region in reach")
        _, k, axis = best
        return Decision(observation.planar_grasp(float(cols[k]), float(rows[k]), float(wrap_angle(axis))), score=1.0)


class HogPolicy(Policy):
    """A HoG baseline as a policy: `samples` candidate patches in the reachable ROI, each scored
    at all 18 angles by the fitted per-bin classifiers (as the CNN scores them); the best
    (patch, angle) is grasped."""

    method = "svm"

    def __init__(self, path: str | Path, samples: int = 800):
        super().__init__()
        self.models, self.samples = HogModels.load(path), samples
        self.name = f"{self.method}:{path}"
        self._knn: dict[int, KNeighborsClassifier | bool] = {}

    def scores(self, features: np.ndarray) -> np.ndarray:
        """Success scores (N x 18) of HoG features."""
        raise NotImplementedError

    def act(self, observation: Observation) -> Decision:
        rows, cols = np.nonzero(observation.reachable(observation.roi_mask))
        if len(rows) == 0:
            return Decision(None, reason="no foreground region in reach")
        lap = Laps()
        pick = self.rng.integers(len(rows), size=self.samples)
        centres = np.c_[cols[pick], rows[pick]].astype(np.float64)
        grey, inverse = distinct_patches(observation.rgb, centres, self.models.patch_px, HOG_PX)
        lap("patches")
        features = hog_of_patches(grey)[inverse]
        lap("HoG")
        scores = self.scores(features)
        lap("inference")
        i, b = divmod(int(np.argmax(scores)), ANGLE_BINS)
        return Decision(observation.planar_grasp(*centres[i], float(bin_centre(b))), float(scores[i, b]),
                        inference_ms=lap.ms["inference"], candidates=centres, candidate_scores=scores,
                        stages_ms=lap.ms)


class SvmPolicy(HogPolicy):
    """HoG + 18 linear SVMs; a bin's score is the logistic of its SVM's margin."""

    method = "svm"

    def scores(self, features: np.ndarray) -> np.ndarray:
        """All 18 margins in one product (the SVMs' weights stacked once), not 18 calls that
        each copy the features: the same scores, a fraction of the time."""
        m = self.models
        out = 1 / (1 + np.exp(-(features.astype(np.float64) @ m.svm_weights.T + m.svm_bias)))
        fixed = ~np.isnan(m.svm_constant)
        out[:, fixed] = m.svm_constant[fixed]
        return out


class KnnPolicy(HogPolicy):
    """HoG + kNN within the angle class; a bin's score is the share of successes among the k
    nearest training patches of that bin."""

    method = "knn"

    def scores(self, features: np.ndarray) -> np.ndarray:
        m = self.models
        out = np.zeros((len(features), ANGLE_BINS))
        for b in range(ANGLE_BINS):
            if b not in self._knn:
                rows = np.flatnonzero(m.bins == b)
                if len(np.unique(m.labels[rows])) == 2:
                    knn = KNeighborsClassifier(n_neighbors=min(m.k, len(rows)))
                    self._knn[b] = knn.fit(m.features[rows], m.labels[rows])
                else:  # one class only: a constant
                    self._knn[b] = bool(len(rows) and m.labels[rows][0])
            knn = self._knn[b]
            out[:, b] = float(knn) if isinstance(knn, bool) else knn.predict_proba(features)[:, 1]
        return out
