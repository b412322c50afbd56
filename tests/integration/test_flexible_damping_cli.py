"""`castsim run` (the default `flexible`, physical line damping) runs a short in-process cast
at 960 line elements and says where its convergence was checked; `flexible-regularised`
names its η = 50 ms a regulariser and points back at the physical default (issue 21 item 1)."""
from __future__ import annotations

import json


def test_a_short_in_process_cast_of_the_default_runs_the_physical_line(castsim):
    code, out, err = castsim.run("run", "--in-process", "--duration", "0.05",
                                 "-o", "phys.mcap", "--json", timeout=120)
    assert code == 0, err
    doc = json.loads(out)
    assert doc["ok"] and doc["scenario"] == "flexible" and doc["line_elements"] == 960
    assert doc["windows"] == 50 and (castsim.cwd / "phys.mcap").stat().st_size > 0
    assert doc["convergence"]["checked"]   # its summary says where its convergence was checked
    assert "`castsim converge flexible --levels 2`" in doc["convergence"]["note"]


def test_show_names_the_regularised_option_s_eta_a_regulariser_and_the_default_s_physical(castsim):
    code, out, err = castsim.run("scenarios", "show", "flexible-regularised", timeout=60)
    assert code == 0, err
    header = out.split("[run]")[0]
    assert "REGULARISERS" in header and "η = 50 ms" in header and "`flexible`" in header
    eta = next(line for line in out.splitlines() if line.startswith("#   line.eta = "))
    assert eta.startswith("#   line.eta = 0.05 s [regulariser, outside]"), eta
    code, out, err = castsim.run("scenarios", "show", "flexible", timeout=60)   # the default
    assert code == 0, err
    assert "η = 5 ms" in out.split("[run]")[0]
    eta = next(line for line in out.splitlines() if line.startswith("#   line.eta = "))
    assert eta.startswith("#   line.eta = 0.005 s  (plausible"), eta
    leader = next(line for line in out.splitlines() if line.startswith("#   line.leader_eta = "))
    assert leader.startswith("#   line.leader_eta = 0.001 s  (plausible 0.00025–0.00333 s, log; the nylon"), leader
    assert "Sepe" in leader and "[outside" not in leader


def test_converge_takes_two_levels_by_itself_where_h4_would_pass_the_element_bound(castsim):
    """`castsim converge` without --levels: three levels, or two with a note where the h/4
    line (here 4 × 600 elements) would pass line.n_elements' bound, as the default's would."""
    args = ("converge", "--duration", "0.002", "--at", "0.002", "--json", "--quiet")
    code, out, err = castsim.run(*args, "--set", "line.n_elements=600", timeout=180)
    doc = json.loads(out.splitlines()[-1])
    assert doc["ok"] and doc["levels"] == 2, (doc, err[-2000:])
    assert any("two levels" in n and "line.n_elements" in n and "2400" in n for n in doc["notes"]), doc["notes"]
    code, out, err = castsim.run(*args, "--set", "line.n_elements=20", timeout=180)
    doc = json.loads(out.splitlines()[-1])
    assert doc["ok"] and doc["levels"] == 3 and not any("two levels" in n for n in doc["notes"]), doc


def test_a_bad_leader_eta_is_one_line_naming_the_key_and_exit_2(castsim):
    for bad, why in (("-1e-3", "must be >= 0"), ("nan", "must be finite"), ("fast", "must be a number")):
        code, out, err = castsim.run("run", "--check", "--set", f"line.leader_eta={bad}", timeout=60)
        assert code == 2 and out == "", (bad, code, err)
        assert len(err.strip().splitlines()) == 1 and "line.leader_eta" in err and why in err, err
    code, out, err = castsim.run("run", "rigid-paper", "--check", "--set", "line.leader_eta=1e-3", timeout=60)
    assert code == 2 and len(err.strip().splitlines()) == 1, err   # Robson's chain: no leader to damp
    assert "line.leader_eta" in err and "needs line.leader_length" in err, err
