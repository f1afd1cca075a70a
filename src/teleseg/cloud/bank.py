"""The model bank: every letter's models in one file that the Cloud serves.

File layout (no pickle; a format any language can read)::

    b"TSGBANK\\n"                 8 bytes, magic
    header length                 8 bytes, unsigned little-endian
    header                        UTF-8 JSON
    payload                       the arrays' bytes, little-endian, C order, back to back

The header holds ``format``, ``version``, the metadata (labels, dt, features, training
parameters and history, data set fingerprint, teleseg version), one entry per array
(``name``, ``dtype``, ``shape``, ``offset``, ``nbytes``) and ``sha256``: the SHA-256 of the
header serialized without that key (sorted keys, compact separators) followed by the payload.
:func:`load_bank` refuses a file whose magic, version, lengths or hash do not match, and a bank
whose arrays have the wrong shapes, are not finite, or hold covariances that are not positive
definite. The same bytes (:meth:`Bank.to_bytes`) are what the Cloud sends over the network.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from .. import __version__
from ..data.features import check_tempo, tempo_factors
from ..models.gaussian import CovarianceError, check_covariances
from ..models.gmm import GMMParams
from ..models.hsmm import DurationModel, HSMMParams
from ..models.segments import SegmentModel

MAGIC = b"TSGBANK\n"
FORMAT = "teleseg-bank"
VERSION = 1


class BankError(ValueError):
    """A bank file that cannot be trusted: the message says what is wrong."""


@dataclass(frozen=True)
class Bank:
    """Every label's models.

    Attributes
    ----------
    labels : tuple of str, length L
    dt : float, seconds between samples the models were trained at
    kinds : features the models see, e.g. ``("pos", "vel")``
    n_dims : position dimensions (2 for letters)
    hsmm : HSMMParams, arrays of shape (L, K, ...); ``duration_pmf`` (L, K, Dmax)
    durations : DurationModel, ``mu`` and ``sigma`` of shape (L, K)
    gmm : GMMParams, arrays of shape (L, K, ...)
    segments : dict label -> SegmentModel (stationary-point segmentation, Protocol I)
    training : dict, JSON: config, per-label EM history, iterations, timings
    data : dict, JSON: data set name, fingerprint, demonstrations per label
    calibration : dict, JSON: the recognizer's cross-validated ``temperature``, emission
        ``dof`` (null: Gaussian) and ``duration_scale`` (empty: none)
    tree : the motion tree of shared beginnings (:class:`teleseg.cloud.tree.MotionTree`;
        None in a bank trained before it existed)
    """

    labels: tuple[str, ...]
    dt: float
    kinds: tuple[str, ...]
    n_dims: int
    hsmm: HSMMParams
    durations: DurationModel
    gmm: GMMParams
    segments: dict
    training: dict
    data: dict
    calibration: dict = field(default_factory=dict)
    tree: object = None

    @property
    def temperature(self) -> float:
        """The recognizer's calibrated temperature (1 where the bank was not calibrated)."""
        return float(self.calibration.get("temperature", 1.0))

    @property
    def dof(self) -> float:
        """The recognizer's calibrated emission degrees of freedom (inf: Gaussian, also where
        the bank was not calibrated)."""
        v = self.calibration.get("dof")
        return float("inf") if v is None else float(v)

    @property
    def duration_scale(self) -> float:
        """The recognizer's calibrated factor on every duration spread (1: the fitted
        spreads, also where the bank was not calibrated); see
        :meth:`teleseg.models.hsmm.DurationModel.sharpened`."""
        return float(self.calibration.get("duration_scale", 1.0))

    def recognition_hsmm(self, duration_scale: float | None = None,
                         tempo: float = 1.0) -> HSMMParams:
        """The HSMMs the recognizer filters: ``hsmm`` with the calibrated duration spreads (or
        those of ``duration_scale``), for an operator who draws ``tempo`` times as fast as the
        demonstrations (:meth:`~teleseg.models.hsmm.DurationModel.retimed` durations, and
        velocity and acceleration means and covariances scaled by
        :func:`~teleseg.data.features.tempo_factors`)."""
        k = self.duration_scale if duration_scale is None else float(duration_scale)
        return self._at(self.hsmm, self.durations, k, tempo)

    def _at(self, hsmm: HSMMParams, durations: DurationModel, k: float,
            tempo: float) -> HSMMParams:
        """``hsmm`` (all letters or one) with ``durations`` sharpened by ``k`` and both
        retimed to ``tempo`` (:meth:`recognition_hsmm`); elementwise, so one letter's model
        is its row of all letters'."""
        tempo = check_tempo(tempo)
        if k == 1.0 and tempo == 1.0:
            return hsmm
        durations = durations.sharpened(k) if k != 1.0 else durations
        p = replace(hsmm, duration_pmf=durations.retimed(tempo).pmf())
        if tempo == 1.0:
            return p
        f = tempo_factors(self.kinds, self.n_dims, tempo)
        return replace(p, means=p.means * f, covs=p.covs * np.outer(f, f))

    @property
    def expected_lengths(self) -> np.ndarray:
        """Every label's expected length in samples at the demonstrations' tempo, shape (L,):
        the sum of its states' fitted mean durations (for Gaussian durations, the mean
        length of its training demonstrations)."""
        return self.durations.untruncated_mean().sum(-1)

    def recognizer_summary(self) -> str:
        """The recognizer's calibrated settings, in words (for reports)."""
        emissions = "Gaussian" if np.isinf(self.dof) else f"Student-t, {self.dof:g} dof"
        tempos = self.calibration.get("tempos") or [1.0]
        speeds = "" if tempos == [1.0] else ", for speeds " + ",".join(f"{v:g}" for v in tempos)
        return (f"temperature {self.temperature:.3g}, emissions {emissions}, duration spreads "
                f"x{self.duration_scale:g}{speeds}")

    def with_calibration(self, calibration: dict) -> Bank:
        return replace(self, calibration=dict(calibration))

    def with_tree(self, tree=None) -> Bank:
        """The bank with its motion tree (default: computed from its models,
        :func:`teleseg.cloud.tree.build_tree`)."""
        if tree is None:
            from .tree import build_tree

            tree = build_tree(self)
        return replace(self, tree=tree)

    @property
    def n_states(self) -> int:
        return self.hsmm.n_states

    @property
    def n_features(self) -> int:
        return self.hsmm.means.shape[-1]

    def index(self, label: str) -> int:
        try:
            return self.labels.index(label)
        except ValueError:
            raise KeyError(f"bank has no label {label!r}; it has {''.join(self.labels)}") from None

    def letter_hsmm(self, label: str, tempo: float = 1.0,
                    duration_scale: float = 1.0) -> HSMMParams:
        """One letter's HSMM for synthesis: the fitted durations by default; with ``tempo``
        (and ``duration_scale``) the model of :meth:`recognition_hsmm` with them, the one a
        :class:`~teleseg.recognition.LetterFilter` at that tempo filters, so that its
        ``alpha()`` fits (the same ``Dmax``) and means what the synthesizer reads in it."""
        i = self.index(label)
        if tempo == 1.0 and duration_scale == 1.0:
            return self.hsmm[i]
        d = self.durations  # the letter's row: not all letters' models for one
        return self._at(self.hsmm[i], replace(d, mu=np.asarray(d.mu)[i],
                                              sigma=np.asarray(d.sigma)[i]),
                        float(duration_scale), tempo)

    def letter_gmm(self, label: str) -> GMMParams:
        return self.gmm[self.index(label)]

    # ---------------------------------------------------------------- serialization
    def _arrays_and_meta(self) -> tuple[dict[str, np.ndarray], dict]:
        arrays = {
            "hsmm/initial_probs": self.hsmm.initial_probs,
            "hsmm/transition_matrix": self.hsmm.transition_matrix,
            "hsmm/means": self.hsmm.means,
            "hsmm/covs": self.hsmm.covs,
            "hsmm/duration_pmf": self.hsmm.duration_pmf,
            "durations/mu": self.durations.mu,
            "durations/sigma": self.durations.sigma,
            "gmm/weights": self.gmm.weights,
            "gmm/means": self.gmm.means,
            "gmm/covs": self.gmm.covs,
        }
        seg_meta = {}
        for L in self.labels:
            s = self.segments[L]
            scalars = {}
            for f in fields(SegmentModel):
                v = getattr(s, f.name)
                if isinstance(v, np.ndarray):
                    arrays[f"segments/{L}/{f.name}"] = v
                elif isinstance(v, tuple):
                    arrays[f"segments/{L}/{f.name}"] = np.concatenate(v)
                    arrays[f"segments/{L}/{f.name}.lengths"] = np.array([len(a) for a in v])
                else:
                    scalars[f.name] = v
            seg_meta[L] = scalars
        meta = {
            "labels": list(self.labels),
            "dt": self.dt,
            "kinds": list(self.kinds),
            "n_dims": self.n_dims,
            "duration_kind": self.durations.kind,
            "max_duration": self.durations.max_duration,
            "segments": seg_meta,
            "training": self.training,
            "data": self.data,
            "calibration": self.calibration,
            "teleseg_version": __version__,
        }
        if self.tree is not None:
            meta["tree"], tree_arrays = self.tree.to_parts()
            arrays.update(tree_arrays)
        return arrays, meta

    def to_bytes(self) -> bytes:
        arrays, meta = self._arrays_and_meta()
        return pack(meta, arrays)

    @classmethod
    def from_bytes(cls, blob: bytes, source: str = "<bytes>") -> Bank:
        meta, arrays = unpack(blob, source)
        return cls._from_parts(meta, arrays, source)

    @classmethod
    def _from_parts(cls, meta: dict, arrays: dict[str, np.ndarray], source: str) -> Bank:
        def need(name):
            if name not in arrays:
                raise BankError(f"{source}: array {name!r} missing")
            return arrays[name]

        try:
            labels = tuple(meta["labels"])
            L = len(labels)
            hs = HSMMParams(*(need(f"hsmm/{f}") for f in
                              ("initial_probs", "transition_matrix", "means", "covs",
                               "duration_pmf")))
            K, D = hs.means.shape[-2:]
            dmax = int(meta["max_duration"])
            expect = {
                "hsmm/initial_probs": (L, K), "hsmm/transition_matrix": (L, K, K),
                "hsmm/means": (L, K, D), "hsmm/covs": (L, K, D, D),
                "hsmm/duration_pmf": (L, K, dmax), "durations/mu": (L, K),
                "durations/sigma": (L, K), "gmm/weights": (L, K), "gmm/means": (L, K, D),
                "gmm/covs": (L, K, D, D),
            }
            for name, shape in expect.items():
                a = need(name)
                if a.shape != shape:
                    raise BankError(f"{source}: {name} has shape {a.shape}, expected {shape}")
            for name, a in arrays.items():
                if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                    raise BankError(f"{source}: {name} contains NaN or inf")
            for name in ("hsmm/covs", "gmm/covs"):
                try:
                    check_covariances(arrays[name], name)
                except CovarianceError as exc:
                    raise BankError(f"{source}: {exc}") from None
            for name, axis in (("hsmm/initial_probs", -1), ("hsmm/transition_matrix", -1),
                               ("hsmm/duration_pmf", -1), ("gmm/weights", -1)):
                a = arrays[name]
                if np.any(a < 0) or not np.allclose(a.sum(axis), 1.0, atol=1e-8):
                    raise BankError(f"{source}: {name} is not a probability distribution")
            dur = DurationModel(meta["duration_kind"], need("durations/mu"),
                                need("durations/sigma"), dmax)
            gm = GMMParams(need("gmm/weights"), need("gmm/means"), need("gmm/covs"))
            segs = {}
            for lab in labels:
                kw = dict(meta["segments"][lab])
                for f in fields(SegmentModel):
                    key = f"segments/{lab}/{f.name}"
                    if f.name in kw:
                        continue
                    if key + ".lengths" in arrays:
                        cut = np.cumsum(arrays[key + ".lengths"])[:-1]
                        kw[f.name] = tuple(np.split(need(key), cut))
                    else:
                        kw[f.name] = need(key)
                segs[lab] = SegmentModel(**kw)
            cal = meta.get("calibration", {})
            positive = _positive_number
            for key in ("temperature", "dof", "duration_scale"):
                # absent: not calibrated; dof null: Gaussian emissions
                if key in cal and not (positive(cal[key]) or (key == "dof" and cal[key] is None)):
                    raise BankError(f"{source}: calibration {key} must be a positive number, "
                                    f"got {cal[key]!r}")
            tempos = cal.get("tempos", [1.0])
            if not (isinstance(tempos, list) and tempos and all(map(positive, tempos))):
                raise BankError(f"{source}: calibration tempos must be a list of positive "
                                f"numbers, got {tempos!r}")
            tree = None
            if meta.get("tree") is not None:
                from .tree import MotionTree

                tree = MotionTree.from_parts(meta["tree"], arrays, L, D)
            return cls(labels, float(meta["dt"]), tuple(meta["kinds"]), int(meta["n_dims"]), hs,
                       dur, gm, segs, meta["training"], meta["data"], cal, tree)
        except BankError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise BankError(f"{source}: malformed bank ({type(exc).__name__}: {exc})") from None

    @property
    def content_hash(self) -> str:
        return _hash_of(self.to_bytes())


def _positive_number(v) -> bool:
    """A finite positive JSON number (not a boolean)."""
    return (isinstance(v, (int, float)) and not isinstance(v, bool) and bool(np.isfinite(v))
            and v > 0)


def _canonical(header: dict) -> bytes:
    return json.dumps(header, sort_keys=True, separators=(",", ":")).encode()


def pack(meta: dict, arrays: dict[str, np.ndarray]) -> bytes:
    """Serialize metadata and arrays into the bank layout (see module docstring)."""
    entries, chunks, offset = [], [], 0
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        if a.dtype.kind == "f":
            a = a.astype("<f8")
        elif a.dtype.kind in "iub":
            a = a.astype("<i8")
        else:
            raise BankError(f"array {name!r}: unsupported dtype {a.dtype}")
        b = a.tobytes()
        entries.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape),
                        "offset": offset, "nbytes": len(b)})
        chunks.append(b)
        offset += len(b)
    payload = b"".join(chunks)
    header = {"format": FORMAT, "version": VERSION, "meta": meta, "arrays": entries}
    header["sha256"] = hashlib.sha256(_canonical(header) + payload).hexdigest()
    hbytes = json.dumps(header, sort_keys=True).encode()
    return MAGIC + struct.pack("<Q", len(hbytes)) + hbytes + payload


def _hash_of(blob: bytes) -> str:
    n = struct.unpack("<Q", blob[8:16])[0]
    return json.loads(blob[16:16 + n])["sha256"]


def unpack(blob: bytes, source: str = "<bytes>") -> tuple[dict, dict[str, np.ndarray]]:
    """Parse and verify the bank layout; returns (meta, arrays)."""
    if len(blob) < 16 or blob[:8] != MAGIC:
        raise BankError(f"{source}: not a teleseg bank (bad magic)")
    n = struct.unpack("<Q", blob[8:16])[0]
    if 16 + n > len(blob):
        raise BankError(f"{source}: truncated (header says {n} bytes, file has {len(blob) - 16})")
    try:
        header = json.loads(blob[16:16 + n].decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BankError(f"{source}: header is not valid JSON ({exc})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise BankError(f"{source}: not a teleseg bank (format {header.get('format')!r})")
    if header.get("version") != VERSION:
        raise BankError(f"{source}: bank format version {header.get('version')!r}; this "
                        f"teleseg reads version {VERSION}")
    payload = blob[16 + n:]
    expected = sum(e["nbytes"] for e in header["arrays"])
    if len(payload) != expected:
        raise BankError(f"{source}: payload is {len(payload)} bytes, header lists {expected} "
                        f"(truncated or padded file)")
    claimed = header.pop("sha256", None)
    actual = hashlib.sha256(_canonical(header) + payload).hexdigest()
    if claimed != actual:
        raise BankError(f"{source}: content hash mismatch (header {claimed}, content {actual}):"
                        f" the file was modified or damaged")
    arrays = {}
    for e in header["arrays"]:
        a = np.frombuffer(payload, dtype=np.dtype(e["dtype"]),
                          count=int(np.prod(e["shape"], dtype=int)), offset=e["offset"])
        arrays[e["name"]] = a.reshape(e["shape"]).copy()
    return header["meta"], arrays


def save_bank(bank: Bank, path: str | os.PathLike) -> str:
    """Write ``bank`` atomically; returns its content hash."""
    path = Path(path)
    blob = bank.to_bytes()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    tmp.write_bytes(blob)
    os.replace(tmp, path)
    return _hash_of(blob)


def load_bank(path: str | os.PathLike) -> Bank:
    """Read and verify a bank file (:class:`BankError` on anything suspicious)."""
    path = Path(path)
    try:
        blob = path.read_bytes()
    except OSError as exc:
        raise BankError(f"{path}: cannot read ({exc.strerror})") from None
    return Bank.from_bytes(blob, str(path))
