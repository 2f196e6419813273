"""One results_raw.csv row with every v3 field filled, for tests that vary a few of them."""

from flexbench.evaluation.results import ResultRow

NAN = float("nan")


def result_row(**fields) -> ResultRow:
    """A v3 row of a trained flex policy (matched profile) with `fields` overriding the defaults; n_success and
    fail_timeout follow success_rate and n_episodes unless given."""
    n, success = fields.get("n_episodes", 20), fields.get("success_rate", 1.0)
    base = dict(schema_version=3, run_id="flex-mujoco-0", date_utc="2026-12-12T00:00:00Z", method="flex", algo="td3",
                profile="matched", profile_version=1, train_profile="matched", train_backend="mujoco",
                eval_backend="sapien", robot="none", grasp_mode="none", object_id="o", object_category="cabinet",
                joint_type="prismatic", split="test", seed=0, n_episodes=n, n_success=round(success * n),
                success_rate=success, fail_timeout=n - round(success * n), fail_no_reachable_grasp=0,
                fail_grasp_lost=0, fail_wrong_joint_type=0, fail_sim_error=0, step_cap=200, return_mean=0.0, ep_len_mean=10.0, chi_mean=NAN,
                steps_to_open_censored_mean=NAN, steps_to_open_success_mean=NAN, peak_force_mean=NAN, force_mean=NAN,
                work_mean=NAN, open_fraction_mean=NAN, train_env_steps=100, wall_time_s=1.0, num_envs=24,
                hardware="cpu", flexbench_version="0.1.0", git_commit="x", sim_version="s", config_hash="h")
    return ResultRow(**(base | fields))
