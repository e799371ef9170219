"""The markers of the test suite, given by path and name here rather than in each test file.

* ``live``: every test under tests/live/ (OPC UA over loopback, the live runtime, its historian).
* ``interop``: every test under tests/live/interop/ (they need node-opcua, installed by ``npm ci``).
* ``browser``: every test of tests/dashboard/test_browser.py (Debian's chromium and chromedriver).
* ``slow``: the tests listed in :data:`SLOW` (a test file, or a file and a test name without its
  parameters; a file stands for every test in it), each measured over 4 s of wall time in a full
  run (``pytest -m "" --durations``) on a loaded 2-core machine.

A bare ``pytest -q`` runs every test but the slow, browser and interop ones (``addopts`` in
pyproject.toml); ``bash scripts/test`` (the README's test command, run by .ci/run) and
``pytest -m ""`` run them all.

``bash scripts/test`` spreads the tests over worker processes (pytest-xdist, ``--dist loadgroup``).
Every test of a file in :data:`ONE_WORKER` gets the marker ``xdist_group(<file>)``, so that the file's
tests run in one worker, in order: its module-scoped fixture (a sweep, an MPC study, a server, a lab
of certificates) is then built once, not once per worker. Tests of other files may run side by side;
none of them shares a fixed port or a fixed file with another (servers bind random free ports, outputs go
to tmp_path).

The workers share the package's numba cache, as a user's ``pbrlab sweep --workers N`` does: numba's cache is
made safe for processes that compile at once by :func:`pbrlab.numba_cache.lock_cache_writes` (before it, two
workers on a cold cache left the kernel of ``optics_ufunc`` compiled by one and its gufunc wrapper by the
other, and every later process that loaded them died of a segmentation fault; tests/test_numba_cache_race.py
holds the mend). On a numba that mend refuses (:func:`pbrlab.numba_cache.refusal`), each worker compiles
into a cache of its own instead (:func:`worker_numba_cache`, set here before a test runs, unless the caller set
``NUMBA_CACHE_DIR``; a test's child processes inherit their worker's, so two children of one test that
compile at once still share one, unlocked: pbrlab warns so).

A full run over workers (at least :data:`WARM_MIN_TESTS` tests) first fills that cache, once among the workers
(:func:`_warm_numba_cache`, :mod:`tests.warm`): on a cold cache (a fresh clone) the workers and the child
processes of their tests otherwise compiled the closed loop's signatures side by side, each for itself.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import pytest
from hypothesis import settings

TESTS = Path(__file__).resolve().parent


def worker_numba_cache(environ: Mapping[str, str], refused: str | None) -> str | None:
    """The ``NUMBA_CACHE_DIR`` an xdist worker is to set (``refused``: why pbrlab's lock is not installed), else None.

    None unless in a worker (``PYTEST_XDIST_WORKER``), with ``NUMBA_CACHE_DIR`` unset and the lock refused.
    """
    worker = environ.get("PYTEST_XDIST_WORKER")
    if not worker or environ.get("NUMBA_CACHE_DIR") or refused is None:
        return None
    tree = hashlib.sha256(str(TESTS.parent).encode()).hexdigest()[:12]  # one cache per checkout and worker
    return os.path.join(tempfile.gettempdir(), f"pbrlab-test-numba-{tree}", worker)


if os.environ.get("PYTEST_XDIST_WORKER") and not os.environ.get("NUMBA_CACHE_DIR"):
    from pbrlab import numba_cache  # imports numba (only in a worker): the refusal reads its methods

    _FOLDER = worker_numba_cache(os.environ, numba_cache.refusal())
    if _FOLDER is not None:
        from numba.core import config

        os.environ["NUMBA_CACHE_DIR"] = config.CACHE_DIR = _FOLDER

SLOW: frozenset[str] = frozenset({
    # measured: ``pytest -m "" --durations`` and the wall time between tests of one full run, on this 2-core
    # machine shared with 7 other test runs (load 9-11), so each figure is several times its idle time;
    # listed from 4 s up (a whole file where each of its tests was over 4 s)
    "interop/test_gym.py::test_check_env_passes",  # 34 s
    "interop/test_gym.py::test_vector_env_bad_actions_are_one_clear_error",  # 28 s
    "interop/test_lti.py::test_ip_margins_over_window_and_gain",  # 4 s
    "interop/test_lti.py::test_margins_table_for_the_papers_tunings",  # 12 s
    "live/interop/test_opcua_interop.py::test_generic_client_browses_reads_and_writes_the_virtual_reactor",  # 35 s
    "live/interop/test_opcua_interop.py::test_node_opcua_client_browses_reads_and_writes_the_virtual_reactor",  # 22 s
    "live/interop/test_opcua_interop.py::test_runtime_drives_a_node_opcua_plant_with_a_builtin_controller",  # 25 s
    "live/interop/test_opcua_interop.py::test_transport_reads_and_writes_a_node_opcua_plant_through_a_mapping",  # 28 s
    "live/test_cli_live.py",  # 71 s
    "live/test_end_to_end.py",  # 61 s
    "live/test_modelfile_live.py",  # a served plant and a controller, subprocesses
    "live/test_export.py::test_trajectory_columns_are_those_simulate_writes",  # 17 s
    "live/test_faults.py::test_each_fault_is_seen_by_a_client",  # 12 s
    "live/test_faults.py::test_malformed_faults_file_is_one_line",  # 27 s
    "live/test_faults.py::test_server_restart_keeps_address_space_and_plant",  # 16 s
    "live/test_historian.py::test_kill_9_mid_stream_loses_no_committed_tick",  # 25 s
    "live/test_historian.py::test_other_files_get_one_schema_line_and_are_untouched",  # 25 s
    "live/test_opcua.py::test_default_mapping_against_the_virtual_reactor_in_lockstep",  # 25 s
    "live/test_opcua.py::test_missing_nodes_are_named_with_their_paths",  # 15 s
    "live/test_opcua.py::test_reconnect_after_the_server_restarts",  # 32 s
    "live/test_opcua.py::test_security_through_the_transport",  # 16 s
    "live/test_opcua.py::test_statuses_and_timestamps_come_through",  # 12 s
    "live/test_opcua.py::test_wait_update_hears_a_stuck_value_and_a_persistent_bad_status",  # 12 s
    "live/test_opcua.py::test_writes_return_the_per_item_status",  # 15 s
    "live/test_review_fixes.py::test_a_second_writer_in_another_process_is_refused",  # 10 s
    "live/test_review_fixes.py::test_certs_refuse_an_existing_folder_unless_forced",  # 31 s
    "live/test_review_fixes.py::test_mapped_nodes_of_the_wrong_type_or_access_are_refused",  # 19 s
    "live/test_review_fixes.py::test_resume_against_a_fresh_server_is_refused",  # 11 s
    "live/test_review_fixes.py::test_serve_plant_on_a_busy_port_is_one_line",  # 30 s
    "live/test_review_fixes.py::test_the_default_mapping_still_connects",  # 19 s
    "live/test_runtime.py::test_lockstep_light_step_reproduces_simulate",  # 4 s
    "live/test_runtime.py::test_resume_within_the_window_restores_the_controller",  # 5 s
    "live/test_security.py::test_refusals_and_acceptance",  # 21 s
    "live/test_server.py::test_address_space_types_ranges_and_stamps",  # 14 s
    "live/test_server.py::test_horizon_stops_the_plant_and_ignores_commands",  # 18 s
    "live/test_server.py::test_late_command_is_logged_not_applied",  # 17 s
    "live/test_server.py::test_lockstep_reproduces_simulate",  # 26 s
    "live/test_server.py::test_refusals_are_per_item_and_emit_events",  # 19 s
    "live/test_server.py::test_speed_runs_the_clock_at_K_times_wall_time",  # 14 s
    "live/test_server.py::test_watchdog_puts_the_pump_to_safe_D",  # 15 s
    "optimal/test_mpc.py::test_a_pickled_controller_is_small_and_restores_the_same_moves",  # 7 s
    "optimal/test_mpc.py::test_a_solver_that_fails_holds_the_safe_D_and_is_counted",  # 6 s
    "optimal/test_mpc.py::test_every_m_samples_plays_the_plan_between_solves",  # 8 s
    "optimal/test_mpc.py::test_mpc_on_the_plant_without_noise_reaches_the_open_loop_optimum",  # 49 s
    "optimal/test_mpc.py::test_the_mpc_keeps_the_controller_protocol",  # 32 s
    "optimal/test_mpc.py::test_the_unclipped_move_is_recorded",  # 10 s
    "optimal/test_optimal.py::test_both_methods_agree",  # 18 s
    "optimal/test_optimal.py::test_brute_force_over_three_intervals",  # 5 s
    "optimal/test_optimal.py::test_replay_through_simulate",  # 8 s
    "sweep/test_cli_sweep.py::test_ctrl_c_exits_130_and_keeps_finished_chunks_for_resume",  # 14 s
    "sweep/test_cli_sweep.py::test_sweep_writes_the_default_folder_then_refuses_to_overwrite_it",  # 29 s
    "sweep/test_led_sweep.py::test_the_rows_are_the_same_in_workers_and_on_dask",  # 13 s, 20 s
    "sweep/test_led_sweep.py::test_the_tuner_tunes_a_two_input_law_with_an_led",  # 7 s
    "sweep/test_runner.py::test_a_failed_chunk_stops_the_workers_and_raises_its_error",  # 12 s
    "sweep/test_runner.py::test_a_killed_worker_ends_the_sweep_with_one_line",  # 10 s
    "sweep/test_runner.py::test_dask_cluster_gives_the_rows_of_local_mode",  # 29 s
    "sweep/test_runner.py::test_resume_after_kill_9_computes_only_the_missing_chunks",  # 24 s
    "sweep/test_runner.py::test_two_sweeps_started_together_on_a_new_folder",  # 252 s
    "sweep/test_runner.py::test_two_worker_processes_give_the_identical_table",  # 17 s
    "sweep/test_runner.py::test_workers_stop_when_the_caller_stops",  # 17 s
    "sweep/test_spec.py::test_every_combination_exactly_once",  # 4 s
    "sweep/test_spec.py::test_huge_seed_counts_are_refused_at_once",  # 5 s
    "sweep/test_summary.py::test_many_axes_give_marginals_and_binned_random_axes",  # 5 s
    "sweep/test_summary.py::test_summary_figures_of_a_sweep",  # 5 s
    "test_bench_batch.py::test_bench_versions_same_tree",  # 45 s
    "test_cache.py::test_read_only_install_compiles_once",  # 7 s
    "test_numba_cache_race.py::test_processes_compiling_at_once_on_a_cold_cache_each_keep_their_own_signature",  # 12 s
    "test_numba_cache_race.py::test_a_gufunc_compiled_by_two_processes_loads_its_own_wrapper",  # 20 s
    "test_cli_simulate.py::test_reproduce_end_to_end",  # 39 s
    "test_contracts.py::test_private_rule_catches_each_form",  # 5 s
    "test_docs.py::test_site_builds_strict",  # 25 s
    "test_docs.py::test_tutorial_code_runs",  # 8 s
    "test_economic.py::test_mpc_study_keeps_bounds_and_never_beats_the_optimum",  # 13 s
    "test_io.py::test_a_rerun_removes_the_partial_folder_of_a_killed_writer",  # 5 s
    "test_markers.py::test_default_run_leaves_out_browser_and_interop_and_full_run_keeps_them",  # 14 s
    "test_reference.py::test_reference_is_the_plant_under_its_own_pump_sequence",  # 4 s
    "tune/test_tune.py::test_resume_after_kill_9_gives_the_uninterrupted_result",  # 7 s
    # measured again in a run of the default selection over 2 workers (pytest -n 2 --durations, JUnit times
    # summed per test), load 5-7: the tests of 5 s and more added
    "laws/test_toy_law.py::test_the_gym_env_runs_the_law_as_simulate_does",  # 68 s
    "interop/test_gym.py::test_vector_env_steps_each_reactor_as_simulate_does",  # 43 s
    "interop/test_gym.py::test_vector_env_same_seed_same_batch_and_washout_autoreset",  # 41 s
    "test_bench_batch.py::test_bench_batch_quick",  # 40 s
    "test_economic.py::test_mpc_study_spread_lowest_X_and_raw_moves",  # 39 s
    "batch/test_every_parameter.py::test_engine_equals_single_run_for_every_parameter",  # 36 s
    "test_contracts.py::test_contract_breaks_on_the_import_it_forbids",  # 28 s
    "test_readme.py::test_each_python_block_runs_on_its_own",  # 25 s
    "laws/test_toy_law.py::test_compiled_equals_the_python_loop_and_the_batch_row",  # 24 s
    "live/test_export.py::test_log_export_and_control_resume_of_a_damaged_historian_exit_2",  # 23 s
    "live/test_server.py::test_serve_plant_exits_0_after_its_horizon",  # 20 s
    "test_cli_extras.py::test_a_command_whose_extra_is_missing_says_which_install_brings_it",  # 17 s
    "sweep/test_summary.py::test_figure_functions",  # 16 s
    "tune/test_cli_tune.py::test_workers_spread_the_candidates_and_give_the_in_process_tune",  # 13 s
    "live/test_server.py::test_a_double_array_is_refused_with_a_message_that_names_the_array",  # 13 s
    "test_startup.py::test_gymnasium_registration_in_either_order_without_importing_it",  # 13 s
    "live/test_server.py::test_a_command_with_a_bad_or_uncertain_status_is_refused_and_logged",  # 12 s
    "test_cli_extras.py::test_core_commands_run_without_any_optional_stack",  # 12 s
    "live/test_server.py::test_finished_node_through_the_runtime_transports",  # 12 s
    "models/test_lanes.py::test_array_api_gives_the_bits_of_the_scalar_kernel",  # 12 s
    "test_startup.py::test_lazy_numba_gives_the_bits_of_eager_numba_and_hits_the_cache",  # 12 s
    "live/test_server.py::test_speed_start_wait_bounds_the_hold_and_the_watchdog_waits_for_a_client",  # 12 s
    "laws/test_toy_law.py::test_worker_processes_register_the_law_too",  # 11 s
    "live/test_server.py::test_speed_holds_t0_until_a_first_command",  # 11 s
    "live/test_server.py::test_serve_returns_after_the_horizon_and_the_linger",  # 11 s
    "test_startup.py::test_bench_startup_stages_of_the_first_simulate",  # 11 s
    "live/test_export.py::test_an_offline_tool_reads_the_export",  # 10 s
    "tune/test_cli_tune.py::test_spreading_refuses_what_it_cannot_do",  # 10 s
    "test_bench_batch.py::test_bench_memory_quick",  # 10 s
    "batch/test_engine.py::test_batch_plant_matches_solve_ivp",  # 10 s
    "live/test_server.py::test_lockstep_watchdog_is_armed_by_the_first_command",  # 9 s
    "test_cli_extras.py::test_the_modules_behind_reproduce_sweep_and_tune_import_without_any_optional_stack",  # 8 s
    "batch/test_engine.py::test_batch_equals_single_runs",  # 8 s
    "test_startup.py::test_stand_ins_forward_everything_and_probes_load_nothing",  # 7 s
    "tune/test_cli_tune.py::test_dask_spreads_the_candidates_and_gives_the_in_process_tune",  # 7 s
    "interop/test_lti.py::test_linearization_matches_finite_differences_of_the_rate",  # 6 s
    "sweep/test_summary.py::test_write_summary_hand_table",  # 6 s
    "test_simulate.py::test_plant_integration_matches_solve_ivp",  # 6 s
    "live/test_runtime.py::test_each_verdict_holds_d_and_skips_the_controller",  # 5 s
    # measured in a run of the default selection (pytest -n 2 --durations=30, load 8 on 2 cores: 1848 tests in
    # 314 s): the tests of 5 s and more added
    "test_economic.py::test_the_report_renders_every_part",  # 50 s (its module's study, built for it alone)
    "fit/test_estimate.py::test_an_estimate_on_its_bound_is_said_so_not_called_unidentifiable",  # 12 s
    "tune/test_tune.py::test_resume_after_an_interruption_gives_the_uninterrupted_result",  # 12 s
    "test_startup.py::test_first_simulate_loads_only_what_it_uses",  # 11 s
    "test_contracts.py::test_no_private_name_is_used_across_packages",  # 7 s
    "fit/test_cli.py::test_data_hashed_before_the_fit",  # 7 s
    "tune/test_tune.py::test_tune_main_writes_the_result_folder",  # 7 s
    "fit/test_design.py::test_cli_design_writes_the_sequence_and_prints_the_table",  # 6 s
    "tune/test_tune.py::test_folders_refused_before_anything_is_written",  # 6 s
    "fit/test_cli.py::test_output_folder_of_a_fit",  # 6 s
    "test_study_calibration.py::test_a_parameter_on_its_bound_is_kept_there_not_dropped",  # 5 s
    "optimal/test_bad_inputs.py::test_the_inputs_that_hung_fail_at_once",  # 5 s
    # measured in a full run (pytest -m "" -n 2 --durations, the numba cache filled first by tests/warm.py, so that
    # these figures are the tests' own, compiles of the laws registered from tests/laws aside), load 3-4 on 2 cores:
    # the tests of more than 5 s added
    "laws/test_toy_led_law.py::test_a_batch_of_one_and_the_led_columns",  # 78 s
    "laws/test_toy_led_law.py::test_compiled_equals_the_python_loop_and_records_the_sensor",  # 76 s
    "sweep/test_led_sweep.py::test_a_sweep_runs_a_two_input_law_across_led_settings",  # 73 s
    "test_bench_batch.py::test_bench_rate_quick",  # 33 s
    "optimal/test_light_mpc.py::test_the_mpc_with_a_known_end_replays_the_open_loop_optimum",  # 31 s
    "optimal/test_adaptive.py::test_it_keeps_the_controller_protocol",  # 28 s
    "test_light_value_cli.py::test_study_light_writes_the_report",  # 28 s
    "live/test_live_reference.py::test_a_plant_without_reference_node_runs_the_light_step_case_on_a_schedule",  # 23 s
    "fit/test_design.py::test_designed_experiment_narrows_the_widest_interval_at_least_twice",  # 20 s
    "test_study_adaptive.py::test_fast_study_writes_its_folder_and_one_row_per_controller",  # 16 s
    "laws/test_toy_law.py::test_lti_closes_the_loop_of_the_law",  # 15 s
    "optimal/test_adaptive.py::test_with_the_plants_parameters_it_plays_the_non_adaptive_mpc",  # 14 s
    "live/test_live_led.py::test_the_virtual_reactor_s_led_through_the_runtime_reproduces_simulate",  # 14 s
    "live/test_live_reference.py::test_attainable_is_the_offline_attainable_reference_on_the_first_day",  # 12 s
    "test_led.py::test_plant_stepper_and_many_runs",  # 11 s
    "test_growth_rate_study.py::test_the_study_tracks_mu_on_case_1",  # 11 s
    "live/test_review3_fixes.py::test_default_map_leaves_out_the_optional_nodes_an_older_server_lacks",  # 10 s
    "live/test_review3_fixes.py::test_a_node_mapped_explicitly_and_missing_stays_fatal",  # 10 s
    "fit/test_estimate.py::test_profiles_close_on_a_designed_experiment",  # 9 s
    "test_study_calibration.py::test_the_fitted_model_is_the_best_explanation_of_the_designed_data",  # 7 s
    "live/test_live_forecast_node.py::test_the_opcua_transport_reads_an_array_node_as_a_tuple_and_a_bad_one_as_nan",
    "models/test_fill.py::test_repeated_lights_reuse_their_columns_with_the_same_bits",  # 7 s
    "live/test_review3_fixes.py::test_the_runtime_runs_against_a_server_without_the_optional_nodes",  # 6 s
    "live/test_live_reference.py::test_a_resume_goes_on_with_the_attainable_reference",  # 5 s
    "test_light_actuator_study.py::test_light_control_is_worth_something_under_daylight_and_nothing_in_the_dark",  # 5 s
    "optimal/test_light.py::test_light_control_beats_the_best_constant_and_no_led",  # 5 s
    "test_simulate.py::test_one_core_stepped_from_python_gives_the_compiled_loops_bits",  # 5 s
})
"""Slow tests: ``"path/of/file.py"`` (every test of that file, relative to tests/) or ``"path/of/file.py::name"``
(``name`` is ``test`` or ``Class::test``, without parameters: every parameter set of it)."""

ONE_WORKER: frozenset[str] = frozenset({
    # the files (relative to tests/) whose module-scoped fixtures cost seconds to build
    "dashboard/test_browser.py", "laws/test_toy_law.py", "laws/test_toy_led_law.py", "live/test_cli_live.py",
    "live/test_export.py", "live/test_security.py", "models/test_rate_reference.py", "optimal/test_mpc.py",
    "optimal/test_optimal.py", "sweep/test_runner.py", "sweep/test_summary.py", "test_bench_batch.py",
    "test_economic.py", "test_reference.py",
})
"""Files whose tests share one xdist worker (``--dist loadgroup``): ``xdist_group`` named by the file."""

BY_FOLDER = {"live": "live", "live/interop": "interop"}
"""Folder (relative to tests/) -> the marker every test under it gets."""
BY_FILE = {"dashboard/test_browser.py": "browser"}
"""File (relative to tests/) -> the marker every test of it gets."""


def _where(item: pytest.Item) -> tuple[str, str] | None:
    """(file relative to tests/ in POSIX form, ``Class::test`` or ``test`` without parameters) of a test, else None."""
    try:
        rel = Path(str(item.path)).resolve().relative_to(TESTS).as_posix()
    except ValueError:
        return None
    name = item.nodeid.split("::", 1)[1].split("[", 1)[0] if "::" in item.nodeid else ""
    return rel, name


def markers_of(rel: str, name: str) -> set[str]:
    """The markers this file gives the test ``name`` of the file ``rel`` (relative to tests/)."""
    out = {marker for folder, marker in BY_FOLDER.items() if rel.startswith(folder + "/")}
    if rel in BY_FILE:
        out.add(BY_FILE[rel])
    if rel in SLOW or f"{rel}::{name}" in SLOW:
        out.add("slow")
    return out


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Add the markers of :func:`markers_of` to each collected test under tests/."""
    for item in items:
        where = _where(item)
        if where is None:
            continue
        for marker in sorted(markers_of(*where)):
            item.add_marker(marker)
        if where[0] in ONE_WORKER:
            item.add_marker(pytest.mark.xdist_group(where[0]))


def pytest_report_header(config: pytest.Config) -> str | None:
    """Say, when the default selection is in force, how to run every test."""
    if config.getoption("markexpr", ""):
        return f"markers: -m {config.getoption('markexpr')!r}; bash scripts/test or pytest -m \"\" runs every test"
    return None


# Hypothesis's default deadline (200 ms per example) makes a verdict depend on the machine's load and on
# what the first example pays for (numba is loaded, and a compiled function built, on first use): off.
settings.register_profile("pbrlab", deadline=None)
settings.load_profile("pbrlab")


WARM_MIN_TESTS = 1000
"""A parallel run of at least this many tests first fills the numba cache (:mod:`tests.warm`): the full run."""


@pytest.fixture(scope="session", autouse=True)
def _warm_numba_cache(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> None:
    """In each xdist worker of a full run, before its first test: :func:`tests.warm.warm`, shared by the workers.

    The workers of one run share the parent of their base temporary folders (``popen-gwN``), where the locks go.
    """
    if not os.environ.get("PYTEST_XDIST_WORKER") or len(request.session.items) < WARM_MIN_TESTS:
        return
    from tests import warm

    warm.warm(tmp_path_factory.getbasetemp().parent / "numba-warm")
