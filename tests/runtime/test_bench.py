"""Smoke test of odfdist bench on tiny sizes: structure and sanity, not speed."""

import json

from odfdist.cli import main


def test_bench_on_tiny_systems(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--sizes", "8,12", "--subsystems", "2", "--repeats", "1", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert json.loads((out / "bench.json").read_text())["scaling"] == summary["scaling"]
    assert (out / "speedup.png").stat().st_size > 0
    ins = summary["ins"]
    for key in ("full_s", "odf_parallel_critical_s", "odf_parallel_end_to_end_s", "speedup_critical",
                "speedup_end_to_end", "cubic_model"):
        assert ins[key] > 0
    assert abs(ins["cubic_model"] - 10**3 / 7**3) < 1e-12
    assert [r["n"] for r in summary["scaling"]] == [8, 12]
    for r in summary["scaling"]:
        assert r["k"] == 2 and r["full_s"] > 0 and r["odf_parallel_s"] > 0 and r["odf_sequential_s"] > 0
        assert abs(r["speedup"] - r["full_s"] / r["odf_parallel_s"]) < 1e-12
        assert abs(r["parallel_efficiency"] - r["odf_sequential_s"] / r["odf_parallel_s"] / r["cores_used"]) < 1e-12
        # the ODF never beats the optimal filter, and stays finite (stable) on the chain
        assert 1 - 1e-9 <= r["suboptimality"] < 2
    assert ins["speedup_critical_in_workers"] > 0 and summary["details"]["tuned"] is True
    for row in summary["details"]["chain"]:
        # the gain from the worker processes is the one solved in process
        assert row["odf"]["gain_parallel_equals_sequential"] < 1e-9
        # the sequential ODF is the faster of its two measurements (its best case)
        odf = row["odf"]
        both = [odf["sequential_in_one_worker_plus_contraction"], odf["sequential_in_this_process"]]
        assert odf["sequential"]["median"] == min(d["median"] for d in both)
        assert all(d["min"] <= d["median"] <= d["max"] for d in both + [odf["parallel_end_to_end"]])
        sizes = row["odf"]["subsystem_sizes"]
        assert abs(row["odf"]["cubic_model_critical"] - row["n"] ** 3 / max(sizes) ** 3) < 1e-9


def test_bench_rejects_bad_sizes(capsys):
    assert main(["bench", "--sizes", "7"]) == 2
    assert "--sizes: 7" in capsys.readouterr().err
    assert main(["bench", "--sizes", "a,b"]) == 2


def test_bench_takes_any_system_and_its_workers_are_the_subsystem_services(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--system", "chain:n=16,k=3", "--repeats", "1", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    [row] = summary["scaling"]
    assert row["n"] == 16 and row["k"] == 3 and row["odf_parallel_s"] > 0
    # the subsystem services' gains are the ones solved in this process
    assert summary["details"]["chain"][0]["odf"]["gain_parallel_equals_sequential"] < 1e-9
