"""`pfjax bench --quick` (issue: quick was not quick): every measurement, a progress line each,
and no second process (its peak RSS comes from the streamed scan it also times)."""
import ast
import re


def test_bench_quick_tiny(capsys, monkeypatch):
    from pfjax import bench
    from pfjax.cli import main

    def no_subprocess(*a, **k):
        raise AssertionError("--quick must not start a process for the peak RSS")

    monkeypatch.setattr(bench, "peak_rss", no_subprocess)
    assert main(["bench", "--quick", "--config", "tiny"]) == 0
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.startswith("[")]
    assert err.splitlines()[0].startswith("pfjax bench --quick: tiny, T=4, 7 measurements")
    assert len(lines) == 7, err
    steps = [re.match(r"\[(\d+)/7 +([\d.]+) s\] ", ln) for ln in lines]
    assert [int(m.group(1)) for m in steps] == list(range(1, 8))
    elapsed = [float(m.group(2)) for m in steps]
    assert elapsed == sorted(elapsed)
    for what in ("peak RSS T=4:", "peak RSS T=16:", "scan: compile", "matmul fp32:", "loop:", "vmap 2:", "FLOPs/frame"):
        assert sum(what in ln for ln in lines) == 1, what
    res = dict(ln.split(": ", 1) for ln in out.splitlines())
    assert res["config"] == "tiny" and res["T"] == "4"
    rss = ast.literal_eval(res["peak_rss_mb"])  # {T: MB}
    assert set(rss) == {4, 16} and 0 < rss[4] <= rss[16] < 1.1 * rss[4]  # flat: the state is fixed-size
    for k in ("scan_fps", "loop_fps", "compile_s", "flops_per_frame", "matmul_gflops"):
        assert float(res[k]) > 0, k
    assert set(ast.literal_eval(res["vmap_total_fps"])) == {2}
