import pytest

from tasktokens.training.plots import plot_runs, read_runs, read_scalar


def _log(run, name, text):
    scalars = run / "ppo" / "scalars"
    scalars.mkdir(parents=True, exist_ok=True)
    (scalars / f"{name}.csv").write_text(text)
    return run


def test_rows_logged_again_after_a_resume_supersede_the_old_ones(tmp_path):
    scalars = tmp_path / "ppo" / "scalars"
    scalars.mkdir(parents=True)
    # rows at 300 and 400 were logged after the last checkpoint (at 200), then the resumed run went on
    (scalars / "episode_reward.csv").write_text("0,1.0\n200,2.0\n300,3.0\n400,4.0\n300,3.5\n400,4.5\n500,5.0\n")
    assert read_scalar(tmp_path, "episode_reward") == ([0.0, 200.0, 300.0, 400.0, 500.0], [1.0, 2.0, 3.5, 4.5, 5.0])
    # a restart logs from frame 0 again: only the new run remains
    (scalars / "episode_reward.csv").write_text("0,1.0\n200,2.0\n0,9.0\n100,8.0\n")
    assert read_scalar(tmp_path, "episode_reward") == ([0.0, 100.0], [9.0, 8.0])
    assert read_scalar(tmp_path, "never_logged") == ([], [])


def test_seeds_are_read_on_the_frames_all_of_them_logged_and_plotted_as_a_band(tmp_path):
    a = _log(tmp_path / "a", "eval_success_rate", "0,0.0\n100,0.5\n200,1.0\n")
    b = _log(tmp_path / "b", "eval_success_rate", "0,0.2\n100,0.3\n")  # stopped earlier
    frames, values = read_runs([a, b], "eval_success_rate")
    assert frames == [0.0, 100.0] and values.tolist() == [[0.0, 0.5], [0.2, 0.3]]
    assert read_runs([a, b], "never_logged")[1].shape == (2, 0)
    out = plot_runs({"seeds": [a, b], "one": a}, tmp_path / "curves.png")
    assert out.stat().st_size > 0
    with pytest.raises(FileNotFoundError, match="nowhere"):
        plot_runs({"typo": [a, tmp_path / "nowhere"]}, tmp_path / "x.png")


def test_moving_average_over_a_trailing_window():
    from tasktokens.training.plots import moving_average

    assert moving_average([1.0, 3.0, 5.0, 7.0], 2) == [1.0, 2.0, 4.0, 6.0]
    assert moving_average([2.0, 4.0], 10) == [2.0, 3.0]
    with pytest.raises(ValueError, match="window"):
        moving_average([1.0], 0)
