"""``mppi-leg check-model FILE``: what a model has, lacks, and what the library infers."""

from __future__ import annotations

import numpy as np


def report(path: str, foot_body: str | None = None) -> list[str]:
    """The lines ``check-model`` prints for ``path``.

    Raises:
      FileNotFoundError: if there is no such model.
      ValueError: if the model cannot be made ready or no family takes it (the message says
        what to add).
    """
    import mujoco

    from mppi_jax.plant import make_plant_params
    from mppi_jax.prepare import prepare_model
    from mppi_jax.robot import load_robot, model_path
    from mppi_jax.robots import family_of

    path = str(model_path(path))
    m = mujoco.MjModel.from_xml_path(path)
    lines = [
        f"model {path}",
        f"  {m.nq} positions, {m.nv} dofs, {m.nu} motors, timestep {m.opt.timestep:g} s",
    ]
    from mppi_jax.robots import planar_biped

    if len(planar_biped.feet_of(m)) == 2 and foot_body is None:
        return lines + _biped_report(path)
    prep = prepare_model(path, foot_body=foot_body)
    lines += ["prepared:"] + [f"  {n}" for n in prep.notes]
    robot = load_robot(prep)
    fam = family_of(robot)
    lines.append(f"robot: {robot!r}")
    lines.append(f"family: {fam.NAME}")
    limits = ", ".join(
        f"{prep.model.actuator(i).name or prep.model.joint(prep.model.actuator_trnid[i, 0]).name}"
        f" {robot.tau_limits[i, 1]:g} N m"
        for i in range(robot.nu)
    )
    lines.append(f"  motors (joint torque limits, through gear and gain): {limits}")
    base = fam.planar_base(robot)
    lines.append(
        f"  base: slides x, z; pitch {'free' if base.free_pitch else 'held'}"
        + (f", {base.pitch0:.3f} rad at the stance" if base.free_pitch else "")
    )
    cfg = fam.default_config(robot)
    sigma = np.asarray(fam.default_sigma(robot), float) * np.abs(robot.tau_limits).min(axis=1)
    lines.append(
        f"  defaults: N={cfg.num_samples}, T={cfg.horizon}, rollout step "
        f"{(cfg.rollout_dt or cfg.dt) * 1e3:g} ms, observer time "
        f"{cfg.observer_time if cfg.observer_time is None else round(cfg.observer_time, 3)} s, "
        f"noise {np.round(sigma, 3).tolist()} N m, temperature {fam.default_temperature(robot):g}"
    )
    gains = make_plant_params(robot)
    lines.append(f"  Eq 4 gains: Kp {gains.kp.round(3).tolist()}, Kd {gains.kd.round(4).tolist()}")
    lines.append(f"usable: mppi-leg run --model {path} --task hold")
    return lines


def _biped_report(path: str) -> list[str]:
    """The lines for a biped (two feet named foot_<s>, heel_<s>, toe_<s>): its contact sets."""
    from mppi_jax.robots import planar_biped as pb

    b = pb.load_biped(path)
    lines = [f"family: {pb.NAME} (feet {', '.join(b.feet)}): a robot per contact set"]
    for support in (pb.BOTH,) + b.feet:
        r = b.on(support)
        sigma = pb.default_sigma(b, support) * np.abs(r.tau_limits).min(axis=1)
        lines.append(f"  {support}: {r!r}")
        lines.append(f"    noise {np.round(sigma, 3).tolist()} N m")
    lines.append(f"usable: mppi-leg biped --model {path} --task lift")
    return lines


def check_model(args) -> int:
    """Runs ``check-model``: prints :func:`report` (errors go to the CLI's handler)."""
    for line in report(args.file, args.foot_body):
        print(line)
    return 0
