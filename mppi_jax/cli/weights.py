"""``mppi-leg weights``: every cost weight, cost setting and governor parameter, with defaults.

For one model and kind of task: the names ``--weight`` and ``--setting`` take, each with the
model's default and one line on what it does (``defaults.WEIGHT_DOCS``, ``SETTING_DOCS``,
``governor.GOVERNOR_PARAM_DOCS``), and the controller's defaults (N, T, per-joint sigma,
lambda, gains, governor). Nothing is compiled.
"""

from __future__ import annotations

__all__ = ["weights", "weights_table"]


def _value(v) -> str:
    return f"{float(v):g}"


def _section(title: str, values: dict, docs: dict, unused: set) -> list[str]:
    w = max(len(n) for n in values)
    vw = max(7, *(len(_value(v)) for v in values.values()))
    lines = [title, f"  {'name':<{w}}  {'default':>{vw}}  used  what"]
    for name, v in values.items():
        used = "no" if name in unused else "yes"
        lines.append(f"  {name:<{w}}  {_value(v):>{vw}}  {used:<4}  {docs[name]}")
    return lines


def weights_table(model: str, kind: str = "goal") -> str:
    """The table ``mppi-leg weights`` prints for ``model`` and the task ``kind``.

    Raises:
      ValueError: for an unknown model or kind.
    """
    from mppi_jax.plant import make_plant_params
    from mppi_jax.robot import MODELS
    from mppi_jax.robots import family_of, load
    from mppi_jax.robots.planar_leg import defaults, planar_base
    from mppi_jax.robots.planar_leg.governor import GOVERNOR_PARAM_DOCS, GOVERNOR_PARAMS

    if kind not in ("goal", "track"):
        raise ValueError(f"unknown task kind {kind!r}: choose 'goal' or 'track'.")
    try:
        robot = load(model)
    except FileNotFoundError:
        raise ValueError(
            f"unknown model {model!r}: choose one of {sorted(MODELS)} or an MJCF file."
        ) from None
    fam = family_of(robot)
    free = planar_base(robot).free_pitch
    unused = set() if free else set(defaults.FREE_PITCH_ONLY)
    gains = make_plant_params(robot)
    governor = fam.default_governor(robot)

    def joined(a):
        return " ".join(_value(v) for v in a)

    sigma = joined(fam.default_sigma(robot))
    cfg = defaults.default_config(robot)
    step = cfg.dt if cfg.rollout_dt is None else cfg.rollout_dt
    lam = defaults.default_temperature(robot)
    lines = [
        f"mppi-leg weights: {model}, {kind} task: the defaults (--weight NAME=V, --setting "
        "NAME=V override them by name)",
        f"controller: N={cfg.num_samples}, T={cfg.horizon} steps of {step * 1e3:g} ms, "
        f"sigma {sigma} of the torque limits (--sigma scales them), lambda {lam:g}, "
        f"Kp {joined(gains.kp)}, Kd {joined(gains.kd)}"
        + (f", governor {'on' if governor else 'off'}" if kind == "goal" else ""),
    ]
    if unused:
        lines.append("used no: a free-pitch base's term or shape; this model ignores it")
    lines.append("")
    lines += _section(
        "cost weights (--weight NAME=V)", fam.default_weights(robot), defaults.WEIGHT_DOCS, unused
    )
    lines += [""] + _section(
        "cost settings (--setting NAME=V)",
        fam.default_settings(robot),
        defaults.SETTING_DOCS,
        unused,
    )
    if kind == "goal":
        state = "on by default on this model" if governor else "off by default here: --governor on"
        lines += [""] + _section(
            f"governor parameters (--setting NAME=V; the governor is {state})",
            GOVERNOR_PARAMS,
            GOVERNOR_PARAM_DOCS,
            unused,
        )
    return "\n".join(lines)


def weights(args) -> int:
    """Runs the ``weights`` command: prints :func:`weights_table`; the exit code (0)."""
    print(weights_table(args.model, args.task))
    return 0
