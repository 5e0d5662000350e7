"""A direct network for (pi, c), distilled from a PINN Solution's jet, against the exported jet:
its error against orbit collocation and its time per call in C, in one run.

The exported regulator evaluates the network's second-order jet along the exosystem and then
the reconstruction. A direct network (w, mu) -> (pi, c) fitted to that regulator needs neither:
one forward pass, a third of the multiply-adds for the same size. This script measures whether
that pays:

* students fitted to the Solution's (pi, c) on random points of its trained domain (a tenth on
  the rim |w| = R): tanh networks by Adam then L-BFGS, and random features (a fixed tanh layer,
  the output layer by least squares);
* each student's error against the Solution on fresh points, and the Solution's and the
  student's error against orbit collocation on bench/run.py's held-out orbits (the metric of
  regsym.solution.accuracy: |v - ref| / max(1, |ref|), the worst state or input);
* the student's forward pass as C (the export's panels and tanh, one stream instead of three;
  its output checked against the torch student), timed by bench/latency.c in turn with the
  exported jet in float64 and float32 (bench/export.py's runs in turn, so that all see the same
  load).

Usage: python bench/distill.py SOLUTION_DIR [--quick] [--keep DIR]   (a trained PINN: the errors
mean nothing for an untrained one; --quick shortens every fit, for a smoke test; --keep leaves the
C folders and timing executables in DIR). Prints JSON. Not part of `make bench`: a full run fits
for several minutes. Measured: docs/export.md.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.export import LATENCY_RUNS, _pooled, _runs_in_turn, latency_program  # noqa: E402
from bench.run import HELD_OUT  # noqa: E402

STUDENTS = [
    {"kind": "mlp", "hidden": [64, 64], "epochs": 200, "lbfgs": 500},
    {"kind": "mlp", "hidden": [128, 128], "epochs": 200, "lbfgs": 500},
    {"kind": "features", "hidden": [1500]},
]
QUICK = [{"kind": "mlp", "hidden": [16], "epochs": 2, "lbfgs": 5}, {"kind": "features", "hidden": [64]}]
N_FIT, N_CHECK = 20000, 20000


def _names(sol):
    return list(sol.gen.meta["states"]) + list(sol.gen.meta["inputs"])


def _domain_points(sol, n: int, rng):
    a = sol.arrays
    R, lo, hi = float(a["radius"]), a["mu_lo"], a["mu_hi"]
    r = R * np.sqrt(rng.uniform(0, 1, n))
    r[: n // 10] = R
    t = rng.uniform(0, 2 * np.pi, n)
    return np.stack([r * np.cos(t), r * np.sin(t)], 1), lo + (hi - lo) * rng.uniform(0, 1, (n, len(lo)))


def _teacher(sol, w, mu) -> np.ndarray:
    from regsym.solution.protocol import steady_state

    ss = steady_state(sol, w, mu)
    return np.stack([ss[k] for k in _names(sol)], 1)


class Student:
    """tanh layers on inputs scaled to [-1, 1]; the last layer linear, then out_offset + out_scale * y."""

    def __init__(self, sol, layers, off, scale):
        a = sol.arrays
        lo, hi = a["mu_lo"], a["mu_hi"]
        self.in_shift = np.concatenate([np.zeros(2), (lo + hi) / 2])
        self.in_scale = np.concatenate([np.full(2, float(a["radius"])), (hi - lo) / 2])
        self.layers, self.off, self.scale = layers, off, scale  # [(W [out, in], b)], numpy

    def inputs(self, w, mu):
        return (np.concatenate([w, mu], 1) - self.in_shift) / self.in_scale

    def __call__(self, w, mu):
        x = self.inputs(w, mu)
        for k, (W, b) in enumerate(self.layers):
            x = x @ W.T + b
            if k < len(self.layers) - 1:
                x = np.tanh(x)
        return self.off + self.scale * x

    @property
    def parameters(self) -> int:
        return int(sum(W.size + b.size for W, b in self.layers))


def fit_mlp(sol, w, mu, Y, hidden, epochs, lbfgs, seed=0) -> Student:
    """Adam (batch 256, cosine 1e-3 -> 1e-6), then full-batch L-BFGS, on the mean square of the
    metric's error (v - ref) / max(1, |ref|)."""
    torch.manual_seed(seed)
    shell = Student(sol, [], Y.mean(0), Y.std(0) + 1e-12)
    X, Yt = torch.tensor(shell.inputs(w, mu)), torch.tensor(Y)
    Wt = torch.tensor(1 / np.maximum(1, np.abs(Y)))
    off, sc = torch.tensor(shell.off), torch.tensor(shell.scale)
    dims = [X.shape[1], *hidden, Y.shape[1]]
    lin = [torch.nn.Linear(dims[i], dims[i + 1]).double() for i in range(len(dims) - 1)]
    params = [p for m in lin for p in m.parameters()]

    def net(x):
        for m in lin[:-1]:
            x = torch.tanh(m(x))
        return lin[-1](x) * sc + off

    def loss(idx=None):
        x, y, s = (X, Yt, Wt) if idx is None else (X[idx], Yt[idx], Wt[idx])
        return (((net(x) - y) * s) ** 2).mean()

    opt = torch.optim.Adam(params, lr=1e-3)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(epochs, 1), eta_min=1e-6)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(epochs):
        perm = torch.randperm(len(X), generator=gen)
        for i in range(0, len(X), 256):
            opt.zero_grad()
            loss(perm[i : i + 256]).backward()
            opt.step()
        sched.step()
    if lbfgs:
        opt2 = torch.optim.LBFGS(
            params,
            lr=1,
            max_iter=lbfgs,
            history_size=50,
            line_search_fn="strong_wolfe",
            tolerance_grad=1e-14,
            tolerance_change=1e-16,
        )

        def closure():
            opt2.zero_grad()
            value = loss()
            value.backward()
            return value

        opt2.step(closure)
    shell.layers = [(m.weight.detach().numpy().copy(), m.bias.detach().numpy().copy()) for m in lin]
    return shell


def fit_features(sol, w, mu, Y, width, scale=2.0, seed=2) -> Student:
    """Random features: tanh(A x + a) with A, a ~ scale * (N(0, 1), U(-1, 1)), fixed; the output
    layer by least squares (one QR for every output)."""
    rng = np.random.default_rng(seed)
    shell = Student(sol, [], np.zeros(Y.shape[1]), np.ones(Y.shape[1]))
    A, a = scale * rng.normal(size=(width, 3)), scale * rng.uniform(-1, 1, width)
    H = np.concatenate([np.tanh(shell.inputs(w, mu) @ A.T + a), np.ones((len(w), 1))], 1)
    Q, R = np.linalg.qr(H)
    C = np.linalg.solve(R, Q.T @ Y)
    shell.layers = [(A, a), (C[:-1].T.copy(), C[-1].copy())]
    return shell


def orbit_errors(sol, student) -> list[dict]:
    """The Solution's and the student's worst error against orbit collocation on HELD_OUT."""
    from regsym.solution.accuracy import reference_on_orbit, scaled_errors

    names, out = _names(sol), []
    for r, om in HELD_OUT:
        w, m, ref = reference_on_orbit(sol.gen, sol.formulation, r, np.array([om]), anchor=sol.anchor)
        row: dict = {"radius": r, "Omega": om}
        for who, v in (("solution", _teacher(sol, w, m)), ("student", student(w, m))):
            e = scaled_errors({n: v[:, k] for k, n in enumerate(names)}, ref, names)
            worst = max(names, key=lambda n: float(e[n].max()))
            row[who] = {"worst": float(e[worst].max()), "name": worst}
        out.append(row)
    return out


def c_source(student, K: np.ndarray, precision: str, nw: int, nmu: int) -> str:
    """The student as a regsym_export.c (the export's API; bench/latency.c builds on it): the
    export's panels and tanh, one stream (the value) per pass, the inputs in parts for about 16
    chains."""
    from regsym.export.c_kernel import PREFETCH, _floats, _pack, _tanh

    f32 = precision == "float32"
    net_t, block = ("float", 16) if f32 else ("double", 8)
    lit = (lambda v: _floats(v, "f")) if f32 else _floats
    n_in, n_out = student.layers[0][0].shape[1], student.layers[-1][0].shape[0]
    m = K.shape[0]
    n = n_out - m
    parts = [
        "#include <math.h>",
        '#include "regsym_export.h"',
        f"typedef {net_t} net_t;",
        f"#define BLOCK {block}",
        "#define VBYTES (BLOCK * sizeof(net_t))",
        "typedef net_t vblock __attribute__((vector_size(VBYTES)));",
        "static inline vblock load_block(const net_t *p) { vblock v; __builtin_memcpy(&v, p, sizeof v); return v; }",
        f"#define PREFETCH_LINE(p) __builtin_prefetch((const char *)(p) + {PREFETCH}, 0, 3)",
        _tanh(precision),
        f"static const double IN_SHIFT[{n_in}] = {_floats(student.in_shift)};",
        f"static const double IN_SCALE[{n_in}] = {_floats(student.in_scale)};",
        f"static const double OUT_OFFSET[{n_out}] = {_floats(student.off)};",
        f"static const double OUT_SCALE[{n_out}] = {_floats(student.scale)};",
        f"static const double GAIN[{m * n}] = {_floats(K)};",
    ]
    calls, used, widths = [], set(), [n_in]
    for k, (W, b) in enumerate(student.layers):
        Wp, bp, chunks = _pack(W, b, block)
        parts.append(f"static const net_t W{k}[{Wp.size}] __attribute__((aligned(64))) = {lit(Wp)};")
        parts.append(f"static const net_t B{k}[{bp.size}] __attribute__((aligned(64))) = {lit(bp)};")
        widths.append(len(bp))
        p0 = 0
        for g in chunks:
            s = max(1, min(16 // g, W.shape[1] // 8))
            used.add((g, s))
            calls.append(
                f"  vpass_{g}x{s}({W.shape[1]}, W{k} + {p0 * block * W.shape[1]}, B{k} + {p0 * block}, x, "
                f"y + {p0 * block}, {int(k < len(student.layers) - 1)});"
            )
            p0 += g
        calls.append("  { net_t *t = x; x = y; y = t; }")
    for g, s in sorted(used, reverse=True):
        parts.append(f"""static inline void vpass_{g}x{s}(int n_in, const net_t *restrict P, const net_t *restrict b,
                               const net_t *restrict x, net_t *restrict y, int activate) {{
  vblock a[{s}][{g}];
  for (int g = 0; g < {g}; ++g) {{
    a[0][g] = load_block(b + g * BLOCK); for (int s = 1; s < {s}; ++s) a[s][g] = a[0][g] * 0;
  }}
  int j = 0;
  for (; j + {s} <= n_in; j += {s}) {{
#pragma GCC unroll {s}
    for (int s = 0; s < {s}; ++s) {{
      const net_t v = x[j + s];
      const net_t *p = P + (long)(j + s) * {g} * BLOCK;
#pragma GCC unroll {g}
      for (int g = 0; g < {g}; ++g) {{ PREFETCH_LINE(p + g * BLOCK); a[s][g] += load_block(p + g * BLOCK) * v; }}
    }}
  }}
  for (; j < n_in; ++j)
    for (int g = 0; g < {g}; ++g) a[0][g] += load_block(P + ((long)j * {g} + g) * BLOCK) * x[j];
  for (int g = 0; g < {g}; ++g) {{
    for (int s = 1; s < {s}; ++s) a[0][g] += a[s][g];
    const vblock v = activate ? tanh_block(a[0][g]) : a[0][g];
    __builtin_memcpy(y + g * BLOCK, &v, sizeof v);
  }}
}}""")
    parts.append(f"""int regsym_regulator(const double *w, const double *mu, double *pi, double *c) {{
  net_t buf[2][{max(widths)}] __attribute__((aligned(64)));
  net_t *x = buf[0], *y = buf[1];
  for (int j = 0; j < {nw}; ++j) x[j] = (net_t)((w[j] - IN_SHIFT[j]) / IN_SCALE[j]);
  for (int j = {nw}; j < {n_in}; ++j) x[j] = (net_t)((mu[j - {nw}] - IN_SHIFT[j]) / IN_SCALE[j]);
{chr(10).join(calls)}
  for (int i = 0; i < {n}; ++i) pi[i] = OUT_OFFSET[i] + OUT_SCALE[i] * x[i];
  for (int i = 0; i < {m}; ++i) c[i] = OUT_OFFSET[{n} + i] + OUT_SCALE[{n} + i] * x[{n} + i];
  int ok = 1;
  for (int i = 0; i < {n}; ++i) ok &= isfinite(pi[i]);
  for (int i = 0; i < {m}; ++i) ok &= isfinite(c[i]);
  return !ok;
}}

int regsym_controller(const double *x, const double *w, const double *mu, double *u) {{
  double pi[{n}];
  int bad = regsym_regulator(w, mu, pi, u);
  for (int i = 0; i < {m}; ++i)
    for (int j = 0; j < {n}; ++j) u[i] += GAIN[i * {n} + j] * (x[j] - pi[j]);
  return bad;
}}

long regsym_regulator_batch(long n, const double *w, const double *mu, double *pi, double *c) {{
  long bad = 0;
  for (long i = 0; i < n; ++i) bad += regsym_regulator(w + i * {nw}, mu + i * {nmu}, pi + i * {n}, c + i * {m});
  return bad;
}}

long regsym_controller_batch(long n, const double *x, const double *w, const double *mu, double *u) {{
  long bad = 0;
  for (long i = 0; i < n; ++i) bad += regsym_controller(x + i * {n}, w + i * {nw}, mu + i * {nmu}, u + i * {m});
  return bad;
}}
""")
    return "\n".join(parts)


def measure(sol, workdir: Path, students=STUDENTS) -> dict:
    from regsym.closed_loop.simulate import lqr_gain
    from regsym.export import export
    from regsym.export.c_kernel import header
    from regsym.export.c_library import CRegulator, build_shared_library
    from regsym.solution.pinn.arrays import NetworkArrays

    torch.set_num_threads(1)
    K = lqr_gain(sol.gen).K
    meta = sol.gen.meta
    nw, nmu = len(meta["exo_states"]), len(meta["exo_params"])
    t0 = time.perf_counter()
    w, mu = _domain_points(sol, N_FIT, np.random.default_rng(0))
    Y = _teacher(sol, w, mu)
    keep = np.all(np.isfinite(Y), 1)
    w, mu, Y = w[keep], mu[keep], Y[keep]
    wc, muc = _domain_points(sol, N_CHECK, np.random.default_rng(1))
    Yc = _teacher(sol, wc, muc)
    keep = np.all(np.isfinite(Yc), 1)
    wc, muc, Yc = wc[keep], muc[keep], Yc[keep]
    out = {
        "solution_parameters": int(sum(W.size + b.size for W, b in NetworkArrays.from_arrays(sol.arrays).layers)),
        "fit_points": len(Y),
        "check_points": len(Yc),
        "teacher_seconds": time.perf_counter() - t0,
        "metric": "|v - ref| / max(1, |ref|), worst state or input",
        "students": [],
    }
    exes = {}
    for prec in ("float64", "float32"):
        d = export(sol, workdir / f"jet_{prec}", "c", precision=prec)
        exes[f"jet_{prec}"] = latency_program(d, workdir / f"latency_jet_{prec}")
    for spec in students:
        t0 = time.perf_counter()
        if spec["kind"] == "mlp":
            st = fit_mlp(sol, w, mu, Y, spec["hidden"], spec["epochs"], spec["lbfgs"])
        else:
            st = fit_features(sol, w, mu, Y, spec["hidden"][0])
        fit_s = time.perf_counter() - t0
        e = np.abs(st(wc, muc) - Yc) / np.maximum(1, np.abs(Yc))
        orbits = orbit_errors(sol, st)
        ordinary = [o for o in orbits if (o["radius"], o["Omega"]) != (4.0, 1.5)]
        entry = {
            **spec,
            "parameters": st.parameters,
            "fit_seconds": fit_s,
            "vs_solution_fresh_points": {
                "max": float(e.max()),
                "p99": float(np.quantile(e.max(1), 0.99)),
                "median": float(np.median(e.max(1))),
            },
            "vs_orbit_collocation": orbits,
            "worst_ordinary_orbit": {
                "solution": max(o["solution"]["worst"] for o in ordinary),
                "student": max(o["student"]["worst"] for o in ordinary),
            },
        }
        tag = f"{spec['kind']}_{'x'.join(map(str, spec['hidden']))}"
        for prec in ("float64", "float32"):
            d = workdir / f"{tag}_{prec}"
            d.mkdir()
            (d / "regsym_export.h").write_text(header(sol))
            (d / "regsym_export.c").write_text(c_source(st, K, prec, nw, nmu))
            (d / "export.json").write_text(
                json.dumps(
                    {"w": meta["exo_states"], "mu": meta["exo_params"], "x": meta["states"], "u": meta["inputs"]}
                )
            )
            build_shared_library(d)
            pi, c, bad = CRegulator(d).regulator(wc[:200], muc[:200])
            ref = st(wc[:200], muc[:200])
            entry[f"c_{prec}_vs_torch_student"] = float(
                np.max(np.abs(np.concatenate([pi, c], 1) - ref) / np.maximum(1, np.abs(ref)))
            )
            exes[f"{tag}_{prec}"] = latency_program(d, workdir / f"latency_{tag}_{prec}")
        entry["tag"] = tag
        out["students"].append(entry)
    runs = _runs_in_turn(exes)
    out["controller_one_sample_in_c_us"] = {k: _pooled(v, "controller_us") for k, v in runs.items()}
    out["latency_runs"] = LATENCY_RUNS
    return out


def main() -> int:
    if len(sys.argv) < 2:
        print(__doc__)
        return 2
    from regsym.solution.loader import load_solution

    sol = load_solution(sys.argv[1])
    students = QUICK if "--quick" in sys.argv else STUDENTS
    if "--keep" in sys.argv:
        keep = Path(sys.argv[sys.argv.index("--keep") + 1])
        keep.mkdir(parents=True, exist_ok=False)
        print(json.dumps(measure(sol, keep, students), indent=2))
        return 0
    with tempfile.TemporaryDirectory() as d:
        print(json.dumps(measure(sol, Path(d), students), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
