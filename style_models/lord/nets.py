"""The LORD networks (torch): generator with style modulation, the two encoders, the driver.

Shapes: a style-space window is (B, X, 26) (``features.WINDOW_FEATURES``),
standardised per feature; a driver input is (B, width) standardised.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from style_models.lord import head as H
from style_models.lord.config import LordConfig
from style_models.lord.features import JOY_COLS, ROW, SPEED_COLS, WINDOW_FEATURES, driver_width

#: What the driver's output takes from the style codes alone, and the weights it runs with
#: (``Driver.constants``): codes, each layer's ``(scale, beta)``, and the tensors of ``inp``, each layer's
#: ``lin`` and ``head`` as ``(weight, bias)``.
Consts = tuple[torch.Tensor, list[tuple[torch.Tensor, torch.Tensor]], list[tuple[torch.Tensor, torch.Tensor]]]


class Modulated(nn.Module):
    """A linear layer, normalised without affine, then scaled and shifted by the style (AdaIN-like)."""

    def __init__(self, d_in: int, d_out: int, style_dim: int) -> None:
        super().__init__()
        self.lin = nn.Linear(d_in, d_out)
        self.norm = nn.LayerNorm(d_out, elementwise_affine=False)
        self.mod = nn.Linear(style_dim, 2 * d_out)
        nn.init.zeros_(self.mod.weight)
        nn.init.zeros_(self.mod.bias)

    def modulation(self, style: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(1 + gamma(s), beta(s))``: what the layer takes from the style."""
        gamma, beta = self.mod(style).chunk(2, dim=-1)
        return 1.0 + gamma, beta

    def apply(self, h: torch.Tensor, scale: torch.Tensor, beta: torch.Tensor,
              lin: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        """``act(norm(W h) * scale + beta)``, the submodules called through their functions (no hooks).

        ``lin``: ``(weight, bias)`` to use for ``W`` (default the layer's own parameters).
        """
        F = torch.nn.functional
        w, b = lin if lin is not None else (self.lin.weight, self.lin.bias)
        n = F.layer_norm(F.linear(h, w, b), self.norm.normalized_shape, None, None, self.norm.eps)
        return F.silu(n * scale + beta)

    def forward(self, h: torch.Tensor, style: torch.Tensor) -> torch.Tensor:
        """``act(norm(W h) * (1 + gamma(s)) + beta(s))``."""
        return self.apply(h, *self.modulation(style))


class Generator(nn.Module):
    """``G(style, content) -> window`` (B, X, 26): an MLP on the content, modulated by the style."""

    def __init__(self, cfg: LordConfig) -> None:
        super().__init__()
        h = cfg.gen_hidden
        self.window = cfg.window
        self.layers = nn.ModuleList(
            [Modulated(cfg.content_dim, h, cfg.style_dim), Modulated(h, h, cfg.style_dim),
             Modulated(h, h, cfg.style_dim)]
        )
        self.out = nn.Linear(h, cfg.window * WINDOW_FEATURES)

    def forward(self, style: torch.Tensor, content: torch.Tensor) -> torch.Tensor:
        """Reconstruct windows from (B, style_dim) and (B, content_dim)."""
        h = content
        for layer in self.layers:
            h = layer(h, style)
        return self.out(h).view(-1, self.window, WINDOW_FEATURES)


class Encoder(nn.Module):
    """A window (B, X, 26), with the last frame's pose and deflection masked, -> a code."""

    def __init__(self, cfg: LordConfig, out_dim: int) -> None:
        super().__init__()
        h = cfg.gen_hidden
        self.net = nn.Sequential(
            nn.Flatten(), nn.Linear(cfg.window * WINDOW_FEATURES, h), nn.SiLU(), nn.Linear(h, h), nn.SiLU(),
            nn.Linear(h, out_dim),
        )

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        """(B, X, 26) -> (B, out_dim)."""
        return self.net(w)


class Driver(nn.Module):
    """Style code plus what the user sees -> the distribution of the next deflection of each stick axis.

    Returns (B, 2, 2 + 3 M): the raw outputs of ``style_models.lord.head`` per axis.
    """

    def __init__(self, cfg: LordConfig, width: int | None = None, hidden: int | None = None,
                 layers: int | None = None) -> None:
        """``width``, ``hidden``, ``layers``: the input width and size (default: the config's driver)."""
        super().__init__()
        h = cfg.driver_hidden if hidden is None else hidden
        if width is None:
            width = driver_width(cfg.history, cfg.clearance, cfg.clearance_optional)
        self.inp = nn.Linear(width + cfg.style_dim, h)
        self.layers = nn.ModuleList(
            [Modulated(h, h, cfg.style_dim) for _ in range(cfg.driver_layers if layers is None else layers)]
        )
        self.nc = H.width(cfg.components)
        self.head = nn.Linear(h, 2 * self.nc)
        norm = self.layers[0].norm if self.layers else nn.LayerNorm(h, elementwise_affine=False)
        self._norm_args = (norm.normalized_shape, norm.eps)  # for step: no module look-ups in a control step

    def constants(self, style: torch.Tensor, frozen: bool = False) -> Consts:
        """What the output takes from the style codes alone (codes, each layer's modulation), and the weights.

        A user whose code stays fixed computes them once per episode
        (``LordUser``): a control step is mostly per-call overhead at batch 1.
        ``frozen``: the weights detached from autograd (the same storage, so
        the same bits): a batch-1 call on the parameters themselves is
        1.07-1.5x slower, autograd's bookkeeping even under ``no_grad``
        (bench/lord.py, ad-hoc timings). Training takes the parameters
        (``frozen`` False).
        """
        linears = [self.inp, *(layer.lin for layer in self.layers), self.head]
        weights = [(m.weight, m.bias) for m in linears]
        if frozen:
            weights = [(w.detach(), b.detach()) for w, b in weights]
            style = style.detach()
        mods = [layer.modulation(style) for layer in self.layers]
        if frozen:
            mods = [(s.detach(), b.detach()) for s, b in mods]
        return style, mods, weights

    def run(self, x: torch.Tensor, consts: Consts) -> torch.Tensor:
        """(B, width) inputs and :meth:`constants` of (B or 1, style_dim) codes -> (B, 2, 2 + 3 M)."""
        return self.run_joined(torch.cat([x, consts[0]], dim=-1), consts)

    def run_joined(self, xs: torch.Tensor, consts: Consts) -> torch.Tensor:
        """:meth:`run` of inputs already joined with their codes, (B, width + style_dim)."""
        return torch.nn.functional.linear(self.hidden(xs, consts), *consts[2][-1]).view(-1, 2, self.nc)

    def hidden(self, xs: torch.Tensor, consts: Consts) -> torch.Tensor:
        """What the head sees (B, hidden) for inputs joined with codes: :meth:`run_joined` less the head.

        A new person's own head (``user.adapt_head``) is fitted on it.
        """
        F = torch.nn.functional
        _, mods, weights = consts
        h = F.silu(F.linear(xs, *weights[0]))
        for layer, (scale, beta), lin in zip(self.layers, mods, weights[1:-1], strict=True):
            h = h + layer.apply(h, scale, beta, lin)
        return h

    def step(self, xs: torch.Tensor, consts: Consts) -> torch.Tensor:
        """:meth:`run_joined` for a control step, under ``torch.inference_mode`` with frozen constants.

        The same operations in the same order, so the same bits (tested), but in
        place and through torch's functions directly, where a call at batch 1 is
        mostly per-operation overhead (bench/lord.py's "driver network, batch 1"
        row: 0.147-0.190 ms against 0.231 ms with ``run_joined``).
        """
        _, mods, weights = consts
        shape, eps = self._norm_args
        silu, linear = torch._C._nn.silu, torch._C._nn.linear
        h = silu(linear(xs, *weights[0]))
        for (scale, beta), (w, b) in zip(mods, weights[1:-1], strict=True):
            n = torch.layer_norm(linear(h, w, b), shape, None, None, eps)
            n.mul_(scale).add_(beta)
            torch._C._nn.silu_(n)
            h.add_(n)
        return linear(h, *weights[-1]).view(-1, 2, self.nc)

    def forward(self, x: torch.Tensor, style: torch.Tensor) -> torch.Tensor:
        """(B, width) and (B, style_dim) -> (B, 2, 2 + 3 M)."""
        return self.run(x, self.constants(style))


def history_smoothing(cfg: LordConfig) -> torch.Tensor:
    """(width, width) ``S``: the history's speeds and deflections as causal means (``x @ S.T``).

    Each history row's speeds and deflections are replaced by their mean over
    that row and the ``cfg.hand_smoothing - 1`` before it; every other column
    is left as it is. It is what the path trunk of a :class:`ComposedDriver`
    sees: a tremor's 3-5 Hz (and a single jump) averaged out of the history,
    so that what the hand does from step to step is left to the hand trunk.
    """
    width = driver_width(cfg.history, cfg.clearance, cfg.clearance_optional)
    s = torch.eye(width)
    taps = cfg.hand_smoothing
    for j in range(cfg.history):
        first = max(0, j - taps + 1)
        for col in (*SPEED_COLS, *JOY_COLS):
            i = j * ROW + col
            s[i, i] = 0.0
            for r in range(first, j + 1):
                s[i, r * ROW + col] = 1.0 / (j + 1 - first)
    return s


class ComposedDriver(nn.Module):
    """A path trunk and a hand trunk whose head outputs add (``cfg.hand_rows`` > 0).

    docs/style-model-experiments.md, "A path and a hand".

    The style code is cut in two halves: the first conditions the *path*
    trunk (a :class:`Driver` that sees the whole input, with the history's
    speeds and deflections smoothed by :func:`history_smoothing`), the second
    the *hand* trunk (a smaller :class:`Driver` that sees only the last
    ``hand_rows`` history rows' speeds and deflections, unsmoothed). A person
    is then a path half and a hand half, and a new person's code may take
    the one from a weaver and the other from a tremor (``embed_demos`` pulls
    each half toward the trained halves on its own). Both trunks' input
    selections and the code masks are folded into their first layer's
    weight (:meth:`constants`), so a step is two :meth:`Driver.step` calls.
    """

    def __init__(self, cfg: LordConfig) -> None:
        super().__init__()
        width = driver_width(cfg.history, cfg.clearance, cfg.clearance_optional)
        half = cfg.style_dim // 2
        self.width, self.style_dim = width, cfg.style_dim
        self.path = Driver(cfg)
        self.hand_cols = [(cfg.history - cfg.hand_rows + r) * ROW + c for r in range(cfg.hand_rows)
                          for c in (*SPEED_COLS, *JOY_COLS)]
        self.hand = Driver(cfg, width=len(self.hand_cols), hidden=cfg.hand_hidden, layers=2)
        nn.init.zeros_(self.hand.head.weight)  # the hand adds nothing until it learns to
        nn.init.zeros_(self.hand.head.bias)
        mask = torch.zeros(cfg.style_dim)
        mask[:half] = 1.0
        self.register_buffer("path_mask", mask)
        self.register_buffer("hand_mask", 1.0 - mask)
        self.register_buffer("smooth", history_smoothing(cfg))
        self.nc = self.path.nc

    def _first(self, w: torch.Tensor, cols: list[int] | None, mask: torch.Tensor) -> torch.Tensor:
        """A trunk's first weight as one on the whole ``(x, code)``: its columns placed, the mask applied."""
        n = self.width
        if cols is None:  # the path: smoothed history, first half of the code
            return torch.cat([w[:, :n] @ self.smooth, w[:, n:] * mask], dim=1)
        full = w.new_zeros((w.shape[0], n + self.style_dim))
        full[:, cols] = w[:, : len(cols)]
        full[:, n:] = w[:, len(cols):] * mask
        return full

    def constants(self, style: torch.Tensor, frozen: bool = False) -> Any:
        """``(style, path constants, hand constants)``, each trunk's first layer folded (see the class)."""
        out = [style.detach() if frozen else style]
        trunks = ((self.path, None, self.path_mask), (self.hand, self.hand_cols, self.hand_mask))
        for trunk, cols, mask in trunks:
            s, mods, weights = trunk.constants(style * mask, frozen)
            w0 = self._first(weights[0][0], cols, mask)
            weights = [(w0.detach() if frozen else w0, weights[0][1]), *weights[1:]]
            out.append((s, mods, weights))
        return tuple(out)

    def run(self, x: torch.Tensor, consts: Any) -> torch.Tensor:
        """(B, width) inputs and :meth:`constants` -> (B, 2, 2 + 3 M): the two trunks' outputs summed."""
        return self.run_joined(torch.cat([x, consts[0]], dim=-1), consts)

    def run_joined(self, xs: torch.Tensor, consts: Any) -> torch.Tensor:
        """:meth:`run` of inputs already joined with their codes."""
        return self.path.run_joined(xs, consts[1]) + self.hand.run_joined(xs, consts[2])

    def step(self, xs: torch.Tensor, consts: Any) -> torch.Tensor:
        """:meth:`run_joined` for a control step (each trunk's :meth:`Driver.step`)."""
        return self.path.step(xs, consts[1]).add_(self.hand.step(xs, consts[2]))

    def forward(self, x: torch.Tensor, style: torch.Tensor, hand_x: torch.Tensor | None = None,
                hand_keep: torch.Tensor | None = None) -> torch.Tensor:
        """(B, width) and (B, style_dim) -> (B, 2, 2 + 3 M).

        Training only: ``hand_x`` (B, width), the input the hand sees instead
        of ``x`` (``hand_noise``); ``hand_keep`` (B,), a 0/1 weight of each
        sample's hand output (``hand_dropout``).
        """
        consts = self.constants(style)
        xs = torch.cat([x, consts[0]], dim=-1)
        if hand_x is None and hand_keep is None:
            return self.run_joined(xs, consts)
        hs = xs if hand_x is None else torch.cat([hand_x, consts[0]], dim=-1)
        hand = self.hand.run_joined(hs, consts[2])
        if hand_keep is not None:
            hand = hand * hand_keep[:, None, None]
        return self.path.run_joined(xs, consts[1]) + hand


class LordModel(nn.Module):
    """Everything a trained model holds.

    Attributes:
        styles: (P, style_dim) the Stage-1 code of each training person.
        win_mu, win_sd: (26,) window feature standardisation.
        drv_mu, drv_sd: (width,) driver input standardisation.
        style_sd: (1,) spread of the codes, by which the driver sees them divided.
    """

    def __init__(self, cfg: LordConfig, n_persons: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.styles = nn.Parameter(0.05 * torch.randn(n_persons, cfg.style_dim))
        self.generator = Generator(cfg)
        self.style_encoder = Encoder(cfg, cfg.style_dim)
        self.content_encoder = Encoder(cfg, cfg.content_dim)
        self.driver = ComposedDriver(cfg) if cfg.hand_rows else Driver(cfg)
        width = driver_width(cfg.history, cfg.clearance, cfg.clearance_optional)
        self.register_buffer("win_mu", torch.zeros(WINDOW_FEATURES))
        self.register_buffer("win_sd", torch.ones(WINDOW_FEATURES))
        self.register_buffer("drv_mu", torch.zeros(width))
        self.register_buffer("drv_sd", torch.ones(width))
        self.register_buffer("style_sd", torch.ones(1))
        if cfg.code_encoder_epochs > 0:
            # the style encoder refitted to the driver's codes (train.py, "recode"); made last, so that
            # every other weight starts as it does without it
            self.code_encoder = Encoder(cfg, cfg.style_dim)

    def norm_window(self, w: torch.Tensor) -> torch.Tensor:
        """Standardise windows (B, X, 26)."""
        return (w - self.win_mu) / self.win_sd

    def masked(self, wn: torch.Tensor) -> torch.Tensor:
        """Standardised windows with the last frame's pose and deflection set to their mean (0)."""
        from style_models.lord.features import MASKED_COLS

        out = wn.clone()
        out[:, -1, list(MASKED_COLS)] = 0.0
        return out

    def encode_style(self, masked: torch.Tensor) -> torch.Tensor:
        """Per-window style codes (B, style_dim) in the driver's code space.

        The code encoder when the model has one, else the Stage-2 style encoder.
        """
        enc = self.code_encoder if hasattr(self, "code_encoder") else self.style_encoder
        return enc(masked)

    def drive(self, xn: torch.Tensor, style: torch.Tensor, **hand: Any) -> torch.Tensor:
        """Driver outputs (B, 2, 2 + 3 M) for standardised inputs and codes, codes scaled to unit spread.

        ``hand``: a path and a hand's training options (``ComposedDriver.forward``).
        """
        return self.driver(xn, style / self.style_sd, **hand)

    def drive_constants(self, style: torch.Tensor, frozen: bool = False) -> Consts:
        """``Driver.constants`` of codes (B or 1, style_dim) for ``driver.run``: the bits of :meth:`drive`."""
        return self.driver.constants(style / self.style_sd, frozen)

    def norm_driver(self, x: torch.Tensor) -> torch.Tensor:
        """Standardise driver inputs (B, width)."""
        return (x - self.drv_mu) / self.drv_sd
