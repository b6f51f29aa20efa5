"""One grammar for prior specs, shared by scenario files and every CLI.

    SPEC   := KIND [":" PARAM ("," PARAM)*]
    PARAM  := NAME "=" VALUE

Kinds and their parameters (speeds in m/s):

    uniform   half_width=1.0  eps=0
    gaussian  sigma=0.5       eps=0
    informed  model=<shipped> sigma=0.5   (sigma=auto: the spread tunes itself)

``eps`` is the spread (standard deviation) of the exploration noise epsilon added on top of an
uninformed prior; for ``informed``, ``sigma`` is that spread (the paper's sigma). ``model`` is a
path to an ONNX policy (relative paths are taken from the working directory); without it the
shipped model is used. In a TOML scenario the same spec may be written as a table:
``prior = { kind = "gaussian", sigma = 0.5 }``.

Parsing checks the grammar and every value's range and builds nothing: it is cheap, and a spec
naming a model on another computer parses. `PriorSpec.load` is the explicit step that constructs
the prior (for ``informed``: opens and checks the model with onnxruntime).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from agent.priors.base import (
    GaussianPrior,
    Prior,
    UniformPrior,
    check_gaussian,
    check_informed,
    check_uniform,
)


class PriorSpecError(ValueError):
    """Raised when a prior spec does not parse, names a bad parameter or value, or (on `load`)
    cannot be loaded."""


@dataclass(frozen=True)
class _Kind:
    params: Mapping[str, float | str | None]  # name -> default; a str/None default takes text
    check: Callable[..., None]  # the values' ranges, without building anything
    load: Callable[..., Prior]
    auto: frozenset[str] = frozenset()  # numeric parameters that may also be "auto"


AUTO = "auto"
SIGMA_AUTO_START_MPS = 0.5  # where sigma=auto starts: the paper's hand-tuned spread


def _informed(model: str | None, sigma: float | str) -> Prior:
    # Lazy for start-up time, as matplotlib: onnx and onnxruntime take over a second to import,
    # and the world, the coordinator and an agent flying an uninformed prior never need them.
    from agent.priors.informed import InformedPrior

    if sigma == AUTO:
        return InformedPrior(model=model, sigma_mps=SIGMA_AUTO_START_MPS, adaptive=True)
    return InformedPrior(model=model, sigma_mps=float(sigma))


_KINDS: dict[str, _Kind] = {
    "uniform": _Kind(
        {"half_width": 1.0, "eps": 0.0},
        check_uniform,
        lambda half_width, eps: UniformPrior(half_width_mps=half_width, eps_mps=eps),
    ),
    "gaussian": _Kind(
        {"sigma": 0.5, "eps": 0.0},
        check_gaussian,
        lambda sigma, eps: GaussianPrior(sigma_mps=sigma, eps_mps=eps),
    ),
    "informed": _Kind(
        {"model": None, "sigma": 0.5},
        lambda model, sigma: sigma == AUTO or check_informed(sigma),
        _informed,
        auto=frozenset({"sigma"}),
    ),
}


@dataclass(frozen=True)
class PriorSpec:
    """A parsed prior spec: its kind and every parameter, defaults filled in."""

    kind: str
    params: tuple[tuple[str, float | str | None], ...]

    @property
    def model(self) -> str | None:
        """The model path of an ``informed`` spec (None: the shipped model, or another kind)."""
        value = dict(self.params).get("model")
        return value if isinstance(value, str) else None

    def with_model(self, path: str | None) -> PriorSpec:
        """The same spec with its model path replaced (``informed`` only)."""
        if self.kind != "informed":
            raise PriorSpecError(f"prior spec '{self}': only informed takes a model")
        return PriorSpec(self.kind, tuple((k, path if k == "model" else v) for k, v in self.params))

    def load(self) -> Prior:
        """Construct the prior this spec describes (for ``informed``, load and check its model).

        Raises:
            PriorSpecError: the prior cannot be built; for a model, `PriorLoadError`'s message
                (the file and why) follows the spec.
        """
        try:
            return _KINDS[self.kind].load(**dict(self.params))
        except ValueError as e:  # PriorLoadError is a ValueError
            raise PriorSpecError(f"prior spec '{self}': {e}") from e

    def __str__(self) -> str:
        parts = [
            f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
            for k, v in self.params
            if v is not None
        ]
        return self.kind + (":" + ",".join(parts) if parts else "")


def _number(spec: str, name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise PriorSpecError(f"prior spec '{spec}': {name} must be a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise PriorSpecError(
            f"prior spec '{spec}': {name} must be a number, got {value!r}"
        ) from None
    if x != x or x in (float("inf"), float("-inf")):
        raise PriorSpecError(f"prior spec '{spec}': {name} must be finite, got {value!r}")
    return x


def _from_parts(text: str, kind: str, raw: Mapping[str, Any]) -> PriorSpec:
    if kind not in _KINDS:
        raise PriorSpecError(
            f"prior spec '{text}': unknown kind '{kind}', expected one of {sorted(_KINDS)}"
        )
    allowed = _KINDS[kind].params
    unknown = sorted(set(raw) - set(allowed))
    if unknown:
        raise PriorSpecError(
            f"prior spec '{text}': unknown parameter '{unknown[0]}' for {kind}, "
            f"expected any of {sorted(allowed)}"
        )
    params: dict[str, float | str | None] = {}
    for name, default in allowed.items():
        if name in _KINDS[kind].auto and str(raw.get(name, "")).strip() == AUTO:
            params[name] = AUTO
        elif isinstance(default, float):
            params[name] = _number(text, name, raw.get(name, default))
        else:
            value = raw.get(name, default)
            if value is not None and (not isinstance(value, str) or not value.strip()):
                raise PriorSpecError(
                    f"prior spec '{text}': {name} must be a non-empty text, got {value!r}"
                )
            params[name] = None if value is None else value.strip()
    try:
        _KINDS[kind].check(**params)
    except ValueError as e:
        raise PriorSpecError(f"prior spec '{text}': {e}") from None
    return PriorSpec(kind, tuple(params.items()))


def parse_prior_spec(spec: str | Mapping[str, Any]) -> PriorSpec:
    """Parse a spec string (``"gaussian:sigma=0.5"``) or table (``{"kind": "gaussian", ...}``)."""
    if isinstance(spec, Mapping):
        raw = dict(spec)
        kind = raw.pop("kind", None)
        if not isinstance(kind, str):
            raise PriorSpecError(f"prior table {dict(spec)!r}: needs a string 'kind'")
        return _from_parts(str(dict(spec)), kind.strip(), raw)
    if not isinstance(spec, str):
        raise PriorSpecError(f"prior spec must be a string or a table, got {spec!r}")
    text = spec.strip()
    kind, colon, rest = text.partition(":")
    raw: dict[str, str] = {}
    if rest.strip():
        for part in rest.split(","):
            name, eq, value = part.partition("=")
            if not eq or not name.strip():
                raise PriorSpecError(
                    f"prior spec '{text}': expected NAME=VALUE, got '{part.strip()}'"
                )
            if name.strip() in raw:
                raise PriorSpecError(f"prior spec '{text}': '{name.strip()}' given twice")
            raw[name.strip()] = value.strip()
    elif colon or not kind.strip():
        raise PriorSpecError(f"prior spec '{text}': expected KIND[:NAME=VALUE,...]")
    return _from_parts(text, kind.strip(), raw)


def load_prior(spec: str | Mapping[str, Any] | PriorSpec) -> Prior:
    """Parse (if needed) and load a prior.

    Raises:
        PriorSpecError: the spec does not parse or the prior cannot be loaded.
    """
    if not isinstance(spec, PriorSpec):
        spec = parse_prior_spec(spec)
    return spec.load()
