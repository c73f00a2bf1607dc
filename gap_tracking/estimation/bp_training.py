"""Training the BP compensator: back-propagation on MSE in torch, full batch, Adam.

The rows are the features (M, p) of ``compensator.FEATURES`` and the targets
truth - PF estimate (M,) mm. The last ``val_fraction`` of the rows is held out
for validation; the weights come back as a ``BpCompensator`` (numpy inference)
whose ``record`` says how the training went.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from gap_tracking.errors import WeightsError
from gap_tracking.estimation.compensator import BpCompensator


@dataclass(frozen=True)
class TrainSettings:
    """How to train.

    hidden: hidden neurons (None: 2p + 1, Hecht-Nielsen). max_iter, mse_goal: stop at
    whichever comes first (mse on the normalised target). lr: Adam's learning rate.
    val_fraction: the last share of the rows held out for validation. weight_decay: L2
    penalty (Adam); keeps the sigmoids near their linear range, so the network
    extrapolates gently beyond the training range. odd: train and run the network
    mirror-symmetric (``BpCompensator.correction_batch``). bound_mm: the correction's
    clip.
    """

    hidden: int | None = None
    seed: int = 0
    max_iter: int = 3000
    mse_goal: float = 1e-4
    lr: float = 0.02
    val_fraction: float = 0.2
    weight_decay: float = 0.0
    odd: bool = True
    bound_mm: float = 0.05


def train_compensator(x: np.ndarray, y_mm: np.ndarray, features: Sequence[str],
                      settings: TrainSettings = TrainSettings(),
                      record: dict[str, Any] | None = None) -> BpCompensator:
    """Train the network on the rows ``x`` (M, p) and targets ``y_mm`` (M,) (rows with a
    non-finite value are left out); ``record`` is kept in the weights' record."""
    x = np.asarray(x, dtype=float)
    y_mm = np.asarray(y_mm, dtype=float)
    ok = np.isfinite(x).all(axis=1) & np.isfinite(y_mm)
    x, y_mm = x[ok], y_mm[ok]
    if len(x) < 20:
        raise WeightsError(f"only {len(x)} usable training rows; need at least 20")
    n_val = int(round(settings.val_fraction * len(x)))
    xt, yt = x[: len(x) - n_val], y_mm[: len(x) - n_val]
    x_mean, x_std = _normalisation(xt, settings.odd)
    y_std = float(yt.std()) or 1.0
    layers, iters, mse = _fit((xt - x_mean) / x_std, (-xt - x_mean) / x_std, yt / y_std,
                              settings)
    (w1, b1), (w2, b2) = layers
    comp = BpCompensator(features=list(features), w1=w1, b1=b1, w2=w2[0], b2=float(b2[0]),
                         x_mean=x_mean, x_std=x_std, y_std_mm=y_std,
                         bound_mm=settings.bound_mm, odd=settings.odd)
    s = asdict(settings)
    comp.record = {
        **(record or {}),
        "rows_train": int(len(xt)), "rows_validation": int(n_val),
        "iterations": iters, "final_mse_normalised": mse, "mse_goal": s["mse_goal"],
        "learning_rate": s["lr"], "weight_decay": s["weight_decay"], "seed": s["seed"],
        "pf_rmse_train_mm": float(np.sqrt(np.mean(yt ** 2))),
        "pf_bp_rmse_train_mm": _rmse(comp, xt, yt),
        "pf_rmse_validation_mm": float(np.sqrt(np.mean(y_mm[len(xt):] ** 2))) if n_val else None,
        "pf_bp_rmse_validation_mm": _rmse(comp, x[len(xt):], y_mm[len(xt):]) if n_val else None,
    }
    return comp


def _normalisation(xt: np.ndarray, odd: bool) -> tuple[np.ndarray, np.ndarray]:
    """The inputs' offset and scale. An odd network's are centred on 0: the mirror of the
    training inputs then lies where the sigmoids are still near linear, and the network
    extrapolates to the other side of the beam as it fits this one, not from saturated
    units."""
    if odd:
        x_mean, x_std = np.zeros(xt.shape[1]), np.sqrt(np.mean(xt ** 2, axis=0))
    else:
        x_mean, x_std = xt.mean(axis=0), xt.std(axis=0)
    x_std[x_std <= 0] = 1.0
    return x_mean, x_std


def _fit(xn: np.ndarray, xn_mirror: np.ndarray, yn: np.ndarray, settings: TrainSettings
         ) -> tuple[list[tuple[np.ndarray, np.ndarray]], int, float]:
    """Adam on the normalised rows: the two layers' (weight, bias), the iterations run
    and the last mse."""
    import torch

    p = xn.shape[1]
    hidden = 2 * p + 1 if settings.hidden is None else settings.hidden
    gen = torch.Generator().manual_seed(settings.seed)
    net = torch.nn.Sequential(torch.nn.Linear(p, hidden), torch.nn.Sigmoid(),
                              torch.nn.Linear(hidden, 1))
    with torch.no_grad():
        for param in net.parameters():
            param.copy_(torch.empty_like(param).uniform_(-0.5, 0.5, generator=gen))
    xs = torch.tensor(xn, dtype=torch.float64)
    xs_mirror = torch.tensor(xn_mirror, dtype=torch.float64)
    ys = torch.tensor(yn, dtype=torch.float64)
    net = net.double()
    opt = torch.optim.Adam(net.parameters(), lr=settings.lr, weight_decay=settings.weight_decay)

    def _forward() -> Any:
        out = net(xs).squeeze(1)
        return 0.5 * (out - net(xs_mirror).squeeze(1)) if settings.odd else out

    iters, mse = 0, float("inf")
    for iters in range(1, settings.max_iter + 1):
        opt.zero_grad()
        loss = torch.mean((_forward() - ys) ** 2)
        loss.backward()
        opt.step()
        mse = float(loss.detach())
        if mse < settings.mse_goal:
            break
    layers = [(lin.weight.detach().numpy().copy(), lin.bias.detach().numpy().copy())
              for lin in (net[0], net[2])]
    return layers, iters, mse


def _rmse(comp: BpCompensator, xx: np.ndarray, yy: np.ndarray) -> float:
    """The residual RMS (mm) of the targets after the clipped correction."""
    if len(xx) == 0:
        return float("nan")
    corr = np.clip(comp.correction_batch(xx), -comp.bound_mm, comp.bound_mm)
    return float(np.sqrt(np.mean((yy - corr) ** 2)))
