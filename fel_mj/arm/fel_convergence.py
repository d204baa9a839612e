r"""When does the nonlinear MIMO-FEL converge? 000's SPR condition in MIMO form, and its trial-domain twin, on the arm.

FEL's teaching signal is a filtered error: the closed loop turns a torque mismatch delta into
u_fb = L0 delta, L0 = K1 (G + K1)^-1 (000 eq. (25), G the plant's inverse, K1 the feedback). This
study measures, on the arm, the two conditions under which the learning law converges:

1. **000 Theorem 1 in MIMO form, frozen in time.** At postures along the plan, with G(s) the arm's
   inverse dynamics linearised there (J_a s^2 + J_v s + J_q, from finite differences of MuJoCo's
   inverse dynamics: this study reads the model, no learner does) and the PD with the sensor delay,
   K1(s) = (K_P + K_D s) e^{-s d}, the smallest eigenvalue of He L0(jw) = L0(jw) + L0(jw)^H over a
   frequency band. Positive everywhere: L0 is strictly positive real on the band, and the plain
   trial-wise law converges for a small enough gain.
2. **The trial-domain iteration, measured.** A trial-wise law maps the parameter error of trial j to
   that of trial j + 1 by a matrix; its spectral radius below one is convergence. The true
   sensitivity S_true = -d u_fb / d theta along the plan is measured on the arm by finite
   differences (frozen trials with each parameter nudged, the same random draws in each), then

   - the plain law (``law="fel"``), theta += gain (A + eps I)^-1 mean(Y^T u_fb):
     G = (A + eps I)^-1 Y^T S_true / N; the lifted SPR condition is Re eig(G) > 0 on the excited
     directions, and the spectral radius of I - gain G says how fast;
   - the Gauss-Newton law (the default), theta += (S^T S + eps I)^-1 S^T u_fb with S the learner's
     own loop model: G = (S^T S + eps I)^-1 S^T S_true, and rho(I - G), at the parameters after the
     first trial and after the last.

``python scripts/fel_convergence.py`` prints both; docs/learners.md has the measured tables.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fel_mj.arm.api import RunConfig, build_learner, character_task, run_config_trials

__all__ = ["frequency_check", "feature_band", "measured_sensitivity", "iteration_check", "convergence_study", "format_convergence"]


def _jacobians(arm, q, qd, qdd, eps: float = 1e-6):
    """(J_a, J_v, J_q) (2, 2) of the arm's step inverse dynamics at one sample, by central differences."""
    x = [np.asarray(q, float), np.asarray(qd, float), np.asarray(qdd, float)]
    out = []
    for idx in (2, 1, 0):
        J = np.empty((2, 2))
        for j in range(2):
            up = [v.copy() for v in x]
            dn = [v.copy() for v in x]
            up[idx][j] += eps
            dn[idx][j] -= eps
            J[:, j] = (arm.step_inverse_dynamics(*up) - arm.step_inverse_dynamics(*dn)) / (2 * eps)
        out.append(J)
    return tuple(out)


def frequency_check(arm, reference, kp, kd, delay_s: float = 0.0, *, omegas=None, postures: int = 24,
                    feature_band: float = np.inf) -> dict:
    """min over a band of lambda_min(He L0(jw)) at postures along the plan (000 Theorem 1, MIMO).

    Parameters
    ----------
    arm : ArmModel
        Read for its inverse dynamics (a study, not a controller).
    reference : Reference
    kp, kd : (2,)
    delay_s : float [s]
        The sensor delay in the loop.
    omegas : array_like [rad/s], optional
        The band (default 0.1-300 rad/s, log-spaced): above the characters' content and the PD's.
    postures : int
        Samples along the plan.
    feature_band : float [rad/s]
        Also the minimum below this frequency (the band the learner's features occupy, :func:`feature_band`).
    """
    w = np.logspace(-1, np.log10(300.0), 240) if omegas is None else np.asarray(omegas, float)
    s_ = reference.sampled
    idx = np.linspace(0, reference.n_steps - 1, postures).astype(int)
    K_P, K_D = np.diag(np.asarray(kp, float)), np.diag(np.asarray(kd, float))
    worst = []
    for i in idx:
        Ja, Jv, Jq = _jacobians(arm, reference.q[i], s_.qd[i], s_.qdd[i])
        lam_min, at = np.inf, None
        for om in w:
            jw = 1j * om
            K = (K_P + jw * K_D) * np.exp(-jw * delay_s)
            G = Ja * jw * jw + Jv * jw + Jq
            L0 = K @ np.linalg.inv(G + K)
            lam = float(np.linalg.eigvalsh(L0 + L0.conj().T).min())
            if lam < lam_min:
                lam_min, at = lam, om
        lam_feat = np.inf
        for om in w[w <= feature_band]:
            jw = 1j * om
            K = (K_P + jw * K_D) * np.exp(-jw * delay_s)
            L0 = K @ np.linalg.inv(Ja * jw * jw + Jv * jw + Jq + K)
            lam_feat = min(lam_feat, float(np.linalg.eigvalsh(L0 + L0.conj().T).min()))
        worst.append({"sample": int(i), "lambda_min": lam_min, "omega": float(at), "lambda_min_features": lam_feat})
    k = int(np.argmin([p["lambda_min"] for p in worst]))
    feat = float(min(p["lambda_min_features"] for p in worst))
    return {"postures": worst, "min": worst[k]["lambda_min"], "at_sample": worst[k]["sample"],
            "at_omega": worst[k]["omega"], "spr_on_band": bool(worst[k]["lambda_min"] > 0),
            "band_rad_s": [float(w[0]), float(w[-1])], "feature_band_rad_s": float(feature_band),
            "min_on_feature_band": feat, "spr_on_feature_band": bool(feat > 0)}


def feature_band(Y: np.ndarray, dt: float, share: float = 0.99) -> float:
    """The frequency [rad/s] below which ``share`` of a regressor's energy lies (every column together)."""
    F = np.abs(np.fft.rfft(Y.reshape(Y.shape[0], -1), axis=0)) ** 2
    e = F.sum(axis=1)
    c = np.cumsum(e) / e.sum()
    f = np.fft.rfftfreq(Y.shape[0], dt)
    return float(2 * np.pi * f[int(np.searchsorted(c, share))])


def measured_sensitivity(arm, learner, reference, config: RunConfig, *, rel_step: float = 0.05) -> np.ndarray:
    """S_true (N, 2, p) = -d u_fb / d theta along ``reference``, measured on the arm by central differences.

    Each column: two frozen trials with theta_i nudged up and down (the same seed: the same noise
    and hardware draws in both), so only the feedforward differs.
    """
    theta0 = learner.params()["theta"][0].copy()
    p = theta0.size
    scale = learner.basis.param_scale()

    class _Keep:
        def __init__(self):
            self.fb = None

        def on_run_start(self, info): ...

        def on_segment(self, seg):
            if seg.phase == "write":
                self.fb = seg.tau_fb

        def on_event(self, *a): ...

        def on_run_end(self, *a): ...

    def fb(theta):
        learner.load_params({**learner.arm_params(0), "theta": theta})
        k = _Keep()
        run_config_trials(arm, learner, reference, config, trials=1, learn=False, listeners=[k])
        return k.fb

    S = np.empty((reference.n_steps, 2, p))
    try:
        for i in range(p):
            h = rel_step * scale[i]
            d = np.zeros(p)
            d[i] = h
            S[:, :, i] = -(fb(theta0 + d) - fb(theta0 - d)) / (2 * h)
    finally:
        learner.load_params({**learner.arm_params(0), "theta": theta0})
    return S


def iteration_check(learner, reference, S_true: np.ndarray, kp, kd, theta: np.ndarray | None = None) -> dict:
    """Eigenvalues of the trial-domain iteration of both laws, with the measured S_true (module docstring)."""
    Y = learner.regressor(reference)
    n, _, p = Y.shape
    f = Y.reshape(-1, p)
    A = f.T @ f / n
    lam_A = np.linalg.eigvalsh(A)
    eps = learner.regularization * np.trace(A) / p
    St = S_true.reshape(-1, p)
    G_fel = np.linalg.solve(A + eps * np.eye(p), f.T @ St / n)
    ev = np.linalg.eigvals(G_fel)
    excited = np.sort(np.abs(ev))[::-1][: int(np.count_nonzero(lam_A > 1e-6 * lam_A.max()))]
    ev_exc = ev[np.isin(np.abs(ev), excited)]
    gains = np.linspace(0.01, 2.0, 200)
    rho = np.array([np.max(np.abs(1 - g * ev_exc)) for g in gains])
    out: dict[str, Any] = {"fel": {"min_real_eig": float(ev_exc.real.min()), "spr_lifted": bool(ev_exc.real.min() > 0),
                                   "rho_gain_1": float(np.max(np.abs(1 - ev_exc))),
                                   "best_gain": float(gains[int(np.argmin(rho))]), "rho_best": float(rho.min())}}
    th = learner.params()["theta"][0] if theta is None else np.asarray(theta, float)
    S = learner.loop_model(th, reference, kp, kd)
    if S is not None:
        Sf = S.reshape(-1, p)
        H = Sf.T @ Sf / n
        G = np.linalg.solve(H + learner.regularization * np.trace(H) / p * np.eye(p), Sf.T @ St / n)
        out["gauss_newton"] = {"rho": float(np.max(np.abs(1 - np.linalg.eigvals(G)))),
                               "model_error": float(np.linalg.norm(S - S_true) / np.linalg.norm(S_true))}
    else:
        out["gauss_newton"] = None
    return out


def convergence_study(config: RunConfig = RunConfig(), *, char: str = "8", trials: int = 10,
                      learner: str = "nl-mimo-fel") -> dict[str, Any]:
    """Both checks for ``learner`` trained on ``char`` under ``config`` (a hardware profile included)."""
    from fel_mj.arm.api import build_feedback, resolve_seed
    from fel_mj.arm.model import DEFAULT_MODEL, ArmModel

    config = resolve_seed(config)
    arm = ArmModel(config.model or DEFAULT_MODEL)
    ref = character_task(char, config=config)
    fb = build_feedback(config)
    lr = build_learner(config, arm, spec=learner, options=dict(config.controller_options))
    run_config_trials(arm, lr, ref, config, trials=1, learn=True)
    theta1 = lr.params()["theta"][0].copy()
    run_config_trials(arm, lr, ref, config, trials=trials - 1, learn=True)
    S_true = measured_sensitivity(arm, lr, ref, config)
    band = feature_band(lr.regressor(ref), ref.dt)
    freq = frequency_check(arm, ref, fb.kp, fb.kd, config.delay_ms * 1e-3, feature_band=band)
    after_1 = iteration_check(lr, ref, S_true, fb.kp, fb.kd, theta=theta1)
    after_n = iteration_check(lr, ref, S_true, fb.kp, fb.kd)
    return {"char": char, "trials": trials, "hardware": None if config.hardware is None else str(config.hardware),
            "frequency": freq, "after_trial_1": after_1, f"after_trial_{trials}": after_n,
            "n_params": int(lr.n_params)}


def format_convergence(res: dict[str, Any]) -> str:
    f = res["frequency"]
    lines = [f"the {res['char']}, {res['trials']} trials, hardware {res['hardware'] or 'ideal'}:",
             f"  000 Theorem 1, MIMO, frozen along the plan: min lambda(He L0(jw)) = {f['min']:.4f} over "
             f"{f['band_rad_s'][0]:g}-{f['band_rad_s'][1]:g} rad/s (at sample {f['at_sample']}, "
             f"{f['at_omega']:.1f} rad/s): {'SPR on the band' if f['spr_on_band'] else 'NOT SPR on the band'}; "
             f"below {f['feature_band_rad_s']:.1f} rad/s (99 % of the features' energy): "
             f"min {f['min_on_feature_band']:.4f}, {'SPR' if f['spr_on_feature_band'] else 'NOT SPR'}"]
    for key in [k for k in res if k.startswith("after_trial_")]:
        it = res[key]
        fe, gn = it["fel"], it["gauss_newton"]
        lines.append(f"  {key.replace('_', ' ')}: plain law: min Re eig = {fe['min_real_eig']:.3f} "
                     f"({'lifted SPR holds' if fe['spr_lifted'] else 'lifted SPR FAILS'}), rho(gain 1) = "
                     f"{fe['rho_gain_1']:.3f}, best gain {fe['best_gain']:.2f}: rho = {fe['rho_best']:.3f}")
        if gn is not None:
            lines.append(f"      Gauss-Newton through the learner's loop model: rho = {gn['rho']:.2e} "
                         f"(model vs measured sensitivity: {100 * gn['model_error']:.2f} %)")
    return "\n".join(lines)
