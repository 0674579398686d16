"""Sugeno systems in MATLAB's text ``.fis`` format: :func:`save_fis` and :func:`load_fis`.

The format (MATLAB Fuzzy Logic Toolbox, also read and written by fuzzylite): a
``[System]`` section (``Type='sugeno'``, ``AndMethod``, ``DefuzzMethod``, ...),
one ``[InputK]`` and ``[OutputK]`` section per variable with its membership
functions (``MFi='name':'type',[params]``), and ``[Rules]``, one line per rule:
the label index of every input (0: absent), a comma, the output function of
every output, the weight in parentheses and the connective after a colon
(``1 2, 3 (1) : 1``).

What maps onto a :class:`~neurofuzzy.fuzzy.tsk.TSK` (anything else is refused by
name with a :class:`~neurofuzzy.errors.ConfigError`):

| FIS | here |
|---|---|
| ``gaussmf [σ c]``: ``exp(-(x-c)²/(2σ²))`` | ``gaussian``, width ``√2 σ`` |
| ``gbellmf [a b c]`` | ``generalized_bell``, width ``a``, shape ``b`` |
| ``trimf [a b c]`` | ``triangular``, centre ``b``, spreads ``b-a``, ``c-b`` |
| ``trapmf [a b c d]`` | ``trapezoidal``, centre ``(b+c)/2``, core ``(c-b)/2``, spreads ``b-a``, ``d-c`` |
| ``sigmf [a c]``: ``1/(1+exp(-a(x-c)))`` | ``sigmoid``, signed slope ``a``, centre ``c`` |
| ``linear [a_1 .. a_d c]``, ``constant [c]`` | first-order (or, all constant, zero-order) consequents |
| ``AndMethod`` ``prod`` / ``min`` | ``tnorm="product"`` / ``"min"`` |
| ``DefuzzMethod='wtaver'`` | the normalised TSK output |

Decisions: one membership family for every input (a model has one); rule
weights must be 1 and the connective AND; a loaded model is a rule list
(``rules="list"``) on unscaled inputs and outputs (offsets 0, scales 1, labels
in the file's units), so it trains like any other; an input with fewer functions
than the widest is padded with copies of its last one (an input with none, used only
by the consequents, with a copy of another input's first), which no rule uses.
Saving writes the labels and consequents in original units (the model's input
standardisation and output scaling folded in), one output function per rule,
every number with Python's shortest exact ``repr``; ``Range`` is
``offset ± 3 scale`` widened to the label centres (Sugeno evaluation ignores it).
``ImpMethod``/``AggMethod`` do not change a Sugeno ``wtaver`` output; they are
written as ``prod``/``sum`` and not checked on load. ``sigmf`` labels load into our
``Sigmoid`` family (a model with them is built by :func:`~neurofuzzy.fuzzy.tsk.build_tsk`
as placeholders, then given the file's labels; no data initialisation makes sigmoids).

Shape symbols: ``d`` inputs, ``L`` labels, ``R`` rules, ``o`` outputs.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import torch

from ..._files import atomic_write
from ...errors import ConfigError
from .. import membership as M
from .model import TSK, TSKConfig, build_tsk, consequents_in_original_units

__all__ = ["FIS_FAMILIES", "load_fis", "save_fis"]

#: FIS membership type -> (our family, number of parameters).
FIS_FAMILIES = {"gaussmf": ("gaussian", 2), "gbellmf": ("generalized_bell", 3), "trimf": ("triangular", 3),
                "trapmf": ("trapezoidal", 4), "sigmf": ("sigmoid", 2)}
_OUR = {v[0]: k for k, v in FIS_FAMILIES.items()}
_AND = {"prod": "product", "min": "min"}


def _num(v: float) -> str:
    return repr(float(v))


def _fis_params(fam: torch.nn.Module, k: int, lo: torch.Tensor, sc: torch.Tensor) -> list:
    """Per label of input ``k``: the FIS parameters in original units (``x = lo + sc z``)."""
    c = lo[k] + sc[k] * fam.centre[k]  # (L,)
    if isinstance(fam, M.Gaussian):
        return [[sc[k] * w / math.sqrt(2.0), ci] for w, ci in zip(fam.width[k], c)]
    if isinstance(fam, M.Sigmoid):  # s (z - c) = (s / sc) (x - x_c)
        return [[s / sc[k], ci] for s, ci in zip(fam.slope[k], c)]
    if isinstance(fam, M.GeneralizedBell):
        return [[sc[k] * a, b, ci] for a, b, ci in zip(fam.width[k], fam.shape[k], c)]
    left, right = sc[k] * fam._value("left")[k], sc[k] * fam._value("right")[k]
    if isinstance(fam, M.Trapezoidal):
        h = sc[k] * fam._value("core")[k]
        return [[ci - hi - li, ci - hi, ci + hi, ci + hi + ri] for ci, hi, li, ri in zip(c, h, left, right)]
    return [[ci - li, ci, ci + ri] for ci, li, ri in zip(c, left, right)]


def _exportable(model: TSK) -> str:
    """The FIS membership type of ``model``, after refusing what the format cannot hold."""
    cfg = model.config
    if cfg is None:
        raise ConfigError("save_fis needs a TSK built from a TSKConfig (build_tsk, tsk_from_data or load_fis)")
    if len(model.batch_shape):
        raise ConfigError(f"save_fis writes one model; this one holds batch_shape={tuple(model.batch_shape)}")
    if cfg.membership not in _OUR or type(model.antecedent.membership) is not M.MEMBERSHIPS[cfg.membership]:
        raise ConfigError(f"FIS files hold {sorted(_OUR.values())} labels here, got {cfg.membership!r}")
    if cfg.tnorm not in _AND.values():
        raise ConfigError(f"FIS AND methods are prod and min; tnorm={cfg.tnorm!r} has none")
    if cfg.spread:
        raise ConfigError("the spread-credit consequent term (spread=True) has no FIS form")
    return _OUR[cfg.membership]


def _range(off: float, scale: float, centres) -> str:
    lo, hi = min([off - 3 * scale, *centres]), max([off + 3 * scale, *centres])
    return f"[{_num(lo)} {_num(hi)}]"


def save_fis(model: TSK, path, *, name: str = "neurofuzzy", input_names=None, output_names=None) -> Path:
    """Write ``model`` as a Sugeno system in MATLAB's ``.fis`` text format (module docstring), atomically.

    Examples:
        >>> import pathlib, tempfile
        >>> x = torch.linspace(-1, 1, 20, dtype=torch.float64).unsqueeze(-1)
        >>> model = neurofuzzy.tsk_from_data(x, x.squeeze(-1) ** 2, num_labels=3)
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     path = neurofuzzy.save_fis(model, pathlib.Path(tmp) / "model.fis", input_names=["x"])
        ...     first = path.read_text().splitlines()[0]
        >>> first
        '[System]'
    """
    mf_type = _exportable(model)
    d, o, fam = model.d, model.o, model.antecedent.membership
    with torch.no_grad():
        xo, xs = model.x_offset.double(), model.x_scale.double()
        table = model.antecedent.rules.antecedents(d, fam.num_labels)  # (R, d), -1 absent
        coef = consequents_in_original_units(model).double()  # (o, R, d + 1)
        params = [_fis_params(fam, k, xo, xs) for k in range(d)]
    ins = input_names or [f"x{k + 1}" for k in range(d)]
    outs = output_names or [f"y{k + 1}" for k in range(o)]
    R = table.shape[0]
    lines = ["[System]", f"Name='{name}'", "Type='sugeno'", "Version=2.0", f"NumInputs={d}", f"NumOutputs={o}",
             f"NumRules={R}", f"AndMethod='{ {v: k for k, v in _AND.items()}[model.config.tnorm]}'",
             "OrMethod='probor'", "ImpMethod='prod'", "AggMethod='sum'", "DefuzzMethod='wtaver'", ""]
    for k in range(d):
        centres = (xo[k] + xs[k] * fam.centre[k].detach().double()).tolist()
        lines += [f"[Input{k + 1}]", f"Name='{ins[k]}'", f"Range={_range(float(xo[k]), float(xs[k]), centres)}",
                  f"NumMFs={len(params[k])}"]
        lines += [f"MF{i + 1}='L{i + 1}':'{mf_type}',[{' '.join(_num(v) for v in p)}]" for i, p in enumerate(params[k])]
        lines.append("")
    for q in range(o):
        yo, ys = float(model.y_offset[q]), float(model.y_scale[q])
        lines += [f"[Output{q + 1}]", f"Name='{outs[q]}'", f"Range={_range(yo, ys, [])}", f"NumMFs={R}"]
        lines += [f"MF{j + 1}='R{j + 1}':'linear',[{' '.join(_num(v) for v in coef[q, j])}]" for j in range(R)]
        lines.append("")
    lines.append("[Rules]")
    lines += [" ".join(str(int(i) + 1) for i in row) + ", " + " ".join([str(j + 1)] * o) + " (1) : 1"
              for j, row in enumerate(table.tolist())]
    text = "\n".join(lines) + "\n"
    return atomic_write(path, lambda f: f.write(text.encode()))


_MF = re.compile(r"MF(\d+)\s*=\s*'([^']*)'\s*:\s*'(\w+)'\s*,\s*\[([^\]]*)\]")


def _sections(text: str, path) -> dict:
    """``{section: [lines]}``; ``#`` and ``%`` lines are comments."""
    out, cur = {}, None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line[0] in "#%":
            continue
        head = re.fullmatch(r"\[(\w+)\]", line)
        if head:
            cur = head.group(1)
            out[cur] = []
        elif cur is None:
            raise ConfigError(f"{path}: text before the first [Section] of a FIS file: {line!r}")
        else:
            out[cur].append(line)
    return out


def _fields(lines: list) -> tuple[dict, list]:
    """``key=value`` fields (quotes stripped) and the membership functions ``(type, [params])`` in order."""
    fields, mfs = {}, {}
    for line in lines:
        m = _MF.fullmatch(line)
        if m:
            mfs[int(m.group(1))] = (m.group(3).lower(), [float(v) for v in m.group(4).replace(",", " ").split()])
        elif "=" in line:
            k, v = line.split("=", 1)
            fields[k.strip()] = v.strip().strip("'")
    return fields, [mfs[i] for i in sorted(mfs)]


def _rule(line: str, d: int, o: int, path) -> tuple[list, list]:
    """``"i_1 .. i_d, j_1 .. j_o (w) : c"`` -> (0-based label per input, -1 absent; 0-based output per output)."""
    try:
        body, conn = line.rsplit(":", 1)
        body, weight = body.split("(")
        ins, outs = body.split(",")
        li = [int(float(v)) for v in ins.split()]
        lo = [int(float(v)) for v in outs.split()]
        w, c = float(weight.strip(" )")), int(float(conn))
    except ValueError:
        raise ConfigError(f"{path}: cannot read the rule line {line!r} (expected 'i_1 .. i_d, j_1 .. j_o (w) : c')") \
            from None
    if len(li) != d or len(lo) != o:
        raise ConfigError(f"{path}: rule {line!r} needs {d} input and {o} output indices")
    if w != 1.0 or c != 1:
        raise ConfigError(f"{path}: rule {line!r}: only weight 1 and the AND connective (1) are supported")
    if min(li) < 0 or min(lo) < 1:
        raise ConfigError(f"{path}: rule {line!r}: negated labels (NOT) and missing outputs are not supported")
    return [i - 1 for i in li], [j - 1 for j in lo]


def _family(inputs: list, path):
    """The one membership family of all inputs and its parameters padded to ``(d, L)``."""
    types = {t for mfs in inputs for t, _ in mfs}
    if not types:
        raise ConfigError(f"{path}: no input has a membership function")
    if len(types) != 1 or next(iter(types)) not in FIS_FAMILIES:
        raise ConfigError(f"{path}: every input must use one membership type of {sorted(FIS_FAMILIES)}; "
                          f"the file has {sorted(types)}")
    mf_type = types.pop()
    name, n = FIS_FAMILIES[mf_type]
    L = max(len(mfs) for mfs in inputs)
    spare = next(mfs[0] for mfs in inputs if mfs)  # the padding of an input without functions
    inputs = [mfs or [spare] for mfs in inputs]
    p = torch.tensor([[q for _, q in mfs] + [mfs[-1][1]] * (L - len(mfs)) for mfs in inputs],
                     dtype=torch.float64)  # (d, L, n)
    if p.shape[-1] != n:
        raise ConfigError(f"{path}: {mf_type} takes {n} parameters")
    if mf_type == "gaussmf":
        kw = {"centres": p[..., 1], "widths": math.sqrt(2.0) * p[..., 0]}
    elif mf_type == "gbellmf":
        kw = {"centres": p[..., 2], "widths": p[..., 0], "shapes": p[..., 1]}
    elif mf_type == "sigmf":
        kw = {"centres": p[..., 1], "slopes": p[..., 0]}  # signed, non-zero (checked by Sigmoid)
    elif mf_type == "trimf":
        kw = {"centres": p[..., 1], "left": p[..., 1] - p[..., 0], "right": p[..., 2] - p[..., 1]}
    else:
        kw = {"centres": 0.5 * (p[..., 1] + p[..., 2]), "core": 0.5 * (p[..., 2] - p[..., 1]),
              "left": p[..., 1] - p[..., 0], "right": p[..., 3] - p[..., 2]}
    if any(bool((v <= 0).any()) for k, v in kw.items() if k not in ("centres", "slopes")):
        raise ConfigError(f"{path}: {mf_type} widths, shapes and spreads must be > 0 here (degenerate "
                          f"shoulders such as trimf [a a c] have no exact form in our families)")
    return name, M.MEMBERSHIPS[name](len(inputs), **kw, dtype=torch.float64)


def _theta(outputs: list, outs: list, d: int, path) -> tuple[int, torch.Tensor]:
    """Consequent order and ``θ``: ``(o, R, d + 1)`` (order 1) or ``(o, R)`` from the rules' output functions."""
    for mfs in outputs:
        for t, q in mfs:
            if (t, len(q)) not in (("linear", d + 1), ("constant", 1)):
                raise ConfigError(f"{path}: Sugeno outputs must be 'linear' ({d + 1} parameters) or 'constant' "
                                  f"(1), got {t!r} with {len(q)}")
    order = 0 if all(t == "constant" for mfs in outputs for t, _ in mfs) else 1
    rows = []
    for q, mfs in enumerate(outputs):
        try:
            picked = [mfs[r[q]] for r in outs]
        except IndexError:
            raise ConfigError(f"{path}: a rule names an output function that output {q + 1} lacks") from None
        rows.append([p if t == "linear" else [0.0] * d + p for t, p in picked] if order else
                    [p[0] for _, p in picked])
    return order, torch.tensor(rows, dtype=torch.float64)


def load_fis(path) -> TSK:
    """Read a Sugeno system from a MATLAB ``.fis`` text file into a trainable float64 :class:`TSK`.

    What is supported, and the decisions: the module docstring.

    Examples:
        A model written as a ``.fis`` file reads back with the same outputs:

        >>> import pathlib, tempfile
        >>> x = torch.linspace(-1, 1, 20, dtype=torch.float64).unsqueeze(-1)
        >>> model = neurofuzzy.tsk_from_data(x, x.squeeze(-1) ** 2, num_labels=3)
        >>> _ = neurofuzzy.fit_hybrid(model, x, x.squeeze(-1) ** 2, epochs=0)
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     again = neurofuzzy.load_fis(neurofuzzy.save_fis(model, pathlib.Path(tmp) / "model.fis"))
        >>> torch.allclose(again(x), model(x), atol=1e-12)
        True
    """
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read a FIS file at {path}: {exc}") from None
    sec = _sections(text, path)
    system, _ = _fields(sec.get("System", []))
    if system.get("Type", "").lower() != "sugeno" or system.get("DefuzzMethod", "").lower() != "wtaver":
        raise ConfigError(f"{path}: only Sugeno systems with DefuzzMethod 'wtaver' are supported, got Type="
                          f"{system.get('Type')!r}, DefuzzMethod={system.get('DefuzzMethod')!r}")
    tnorm = _AND.get(system.get("AndMethod", "").lower())
    if tnorm is None:
        raise ConfigError(f"{path}: AndMethod must be one of {sorted(_AND)}, got {system.get('AndMethod')!r}")
    try:
        d, o = int(system["NumInputs"]), int(system["NumOutputs"])
        inputs = [_fields(sec[f"Input{k + 1}"])[1] for k in range(d)]
        outputs = [_fields(sec[f"Output{k + 1}"])[1] for k in range(o)]
    except (KeyError, ValueError) as exc:
        raise ConfigError(f"{path}: incomplete FIS file (missing or bad {exc})") from None
    rules = [_rule(line, d, o, path) for line in sec.get("Rules", [])]
    if not rules:
        raise ConfigError(f"{path}: a FIS model needs at least one rule")
    for labels, _ in rules:
        if any(i >= len(mfs) for i, mfs in zip(labels, inputs)):
            raise ConfigError(f"{path}: a rule names label {[i + 1 for i in labels]}, beyond an input's "
                              f"NumMFs {[len(mfs) for mfs in inputs]}")
    name, fam = _family(inputs, path)
    order, theta = _theta(outputs, [r[1] for r in rules], d, path)
    config = TSKConfig(d=d, o=o, rules="list", num_labels=fam.num_labels, rule_table=[r[0] for r in rules],
                       membership=name, tnorm=tnorm, firing="auto", order=order)
    model = build_tsk(config)
    with torch.no_grad():
        model.antecedent.membership.load_state_dict(fam.state_dict())
        model.consequent.theta.copy_(theta)
    return model
