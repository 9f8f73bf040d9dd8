"""The benchmark script runs end to end and reports every figure it promises (no timing asserted)."""

import pytest
import torch

from mononerf import bench


def test_bench_reports_every_part_and_the_bf16_deviation(capsys):
    report = bench.main(
        ["--configs", "64x64x4x1", "--parts", "train,inference,renderer", "--steps", "1", "--warmup", "0",
         "--precision", "bf16", "--no-profile", "--threads", "1", "--matmul-size", "256"]
    )
    result = report["configs"]["64x64x4x1"]
    train, inference, renderer = result["train"], result["inference"], result["renderer"]
    assert train["step_s"] > 0 and train["peak_memory_mb"] > 0
    assert 0 < train["tensor_peak_mb"] < train["peak_memory_mb"]
    assert train["page_faults_per_step"] >= 0 and train["system_s_per_step"] >= 0
    assert len(train["page_faults_all"]) == len(train["system_s_all"]) == len(train["step_s_all"]) == 1
    assert train["flops"]["total"] > 0 and 0 < train["flop_ratio_to_matmul"]
    assert inference["views_per_s"] > 0 and inference["mpi_build_ms"] > 0
    assert renderer["bandwidth_bound_ms"] > 0 and renderer["ratio_to_bound"] > 0
    for key in ("fwd_ms", "fwd_bwd_ms", "fwd_bwd_ms_pytorch_path", "fwd_bwd_ms_pose_grad"):
        assert renderer[key] > 0, key  # how they compare is the machine's moment, not asserted
    deviation = result["bf16_deviation"]
    assert 0 <= deviation["loss_rel_dev"] < 0.05
    assert -1 <= deviation["grad_cosine"] <= 1
    assert 0 <= deviation["view_rgb_mean_abs_dev"] < 0.05
    captured = capsys.readouterr()
    assert "bf16 vs fp32" in captured.err
    capability = report["machine"]["cpu_capability"]  # which CPU generation the figures come from
    assert capability and f"CPU {capability} kernels" in captured.out + captured.err


def test_an_experiment_name_benchmarks_that_experiment():
    config = bench.BenchConfig.parse("demo")
    assert (config.size, str(config)) == ("64x64x8x4", "demo")
    cfg = bench.compose_config(config, [])
    assert cfg.model.num_scales == 2 and cfg.optim.optimizer.lr == 3.0e-4  # conf/experiment/demo.yaml
    assert bench.compose_config(bench.BenchConfig.parse("64x64x8x4"), []).model.num_scales == 4


def test_bad_configs_and_overrides_exit_with_their_message(capsys):
    with pytest.raises(SystemExit, match="name an experiment \\(demo, .*got 'dem'"):
        bench.main(["--configs", "dem"])
    with pytest.raises(SystemExit, match="config '32x32x4x1': H and W must be positive multiples of 32 .* at least 64"):
        bench.main(["--configs", "64x64x4x1,32x32x4x1"])
    with pytest.raises(SystemExit, match="cannot compose .*model.nonsense"):
        bench.compose_config(bench.BenchConfig.parse("demo"), ["model.nonsense=3"])
    with pytest.raises(SystemExit):  # argparse's one line, not an empty median after the run
        bench.main(["--steps", "0"])
    assert "argument --steps: must be a whole number of at least 1, got '0'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench.main(["--warmup", "-1"])
    assert "argument --warmup: must be a whole number of at least 0, got '-1'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench.main(["--parts", "train,bogus"])
    assert "argument --parts: bogus: not one of train, inference, renderer, data" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="config '64x64x1x4': at least 2 planes"):
        bench.main(["--configs", "64x64x1x4"])
    with pytest.raises(SystemExit, match="--json /nonexistent/x.json: no such folder /nonexistent"):  # before any run
        bench.main(["--configs", "64x64x8x4", "--json", "/nonexistent/x.json"])
    with pytest.raises(SystemExit, match="--device tpu: not a device"):
        bench.main(["--device", "tpu"])
    if not torch.cuda.is_available():
        with pytest.raises(SystemExit, match="--device cuda: torch sees no CUDA GPU here"):
            bench.main(["--device", "cuda"])


def test_missing_data_is_reported_with_the_other_figures_and_repeats_are_kept(tmp_path, capsys):
    report = bench.main(
        ["--configs", "64x64x4x1,64x64x4x1", "--parts", "inference,data", "--threads", "1", "--matmul-size", "256",
         "--override", f"data.root={tmp_path / 'synthetic'}"]
    )
    assert list(report["configs"]) == ["64x64x4x1", "64x64x4x1 (2)"]  # each run in its own process
    for result in report["configs"].values():
        assert result["size"] == "64x64x4x1" and result["inference"]["views_per_s"] > 0
        assert "no data to load" in result["data"]["error"] and "make data" in result["data"]["error"]
    assert capsys.readouterr().err.count("error: no data to load") == 2
