"""`nmpcb bench tables`: the CI-sized run end to end, resuming, and the perception variant.

The run resumes from its journal; the perception variant is of one run.
"""
import json
import signal

from nmpcb_bringup import cli
from nmpcb_bringup.launcher import interrupted_by_signals
from nmpcb_evaluation.bench import tables
from nmpcb_evaluation.bench.jobs import run_jobs


def test_quick_tables_run_prints_the_papers_tables_and_resumes_from_its_journal(tmp_path, capsys):
    journal, first, second = tmp_path / 'runs.jsonl', tmp_path / 'first.json', tmp_path / 'second.json'
    assert cli.main(['bench', 'tables', '--quick', '--json', str(first), '--journal', str(journal)]) == 0
    printed = capsys.readouterr()
    assert '**Table I: random square scenarios**, obstacles known' in printed.out
    assert '| Neural Dubins + MDD-I | ' in printed.out and '(0.86)' in printed.out and '(0.76)' in printed.out
    rows = json.loads(first.read_text())
    assert {(r['planner'], r['scenario']) for r in rows} == {
        (p, k) for p, _ in tables.QUICK_PAIRS for k in tables.PAPER_FAMILIES}
    for row in rows:
        assert row['runs'] == 3 and row['collisions'] == 0 and 0.0 <= row['success_rate'] <= 1.0
        assert row['min_clearance_m'] > 0.0
    assert len(journal.read_text().splitlines()) == 3 * len(rows)

    # A rerun with the same journal runs nothing again and reports the same figures.
    assert cli.main(['bench', 'tables', '--quick', '--json', str(second), '--journal', str(journal)]) == 0
    assert 'taken from' in capsys.readouterr().err
    assert json.loads(second.read_text()) == rows


def test_a_journal_cut_short_reruns_only_the_unfinished_jobs(tmp_path):
    journal = tmp_path / 'runs.jsonl'
    assert sorted(r['n'] for r in run_jobs([(1,), (2,)], _square, 'test', 1, journal)) == [1, 4]
    kept = journal.read_text().splitlines()[0]
    journal.write_text(kept + '\n{"job": "[2]", "res')          # killed in the middle of a line
    calls = tmp_path / 'calls'
    results = run_jobs([(1,), (2,), (3,)], _Counted(calls), 'test', 1, journal)
    assert sorted(r['n'] for r in results) == [1, 4, 9]
    done = json.loads(json.loads(kept)['job'])[0]
    assert sorted(int(n) for n in calls.read_text().split()) == sorted({1, 2, 3} - {done})


def test_perceived_obstacles_drive_the_same_closed_loop():
    run = tables._run(('neural_dubins', 'mdd1', 'square', 0, True, 'sim_paper', 1.0))
    assert run['obstacles'] == 'perceived'
    assert run['outcome'] == 'goal_reached' and run['min_clearance_m'] > 0.3


def test_an_option_a_benchmark_does_not_take_is_refused(capsys):
    assert cli.main(['bench', 'sim', '--perception']) == 2
    assert '--perception does not apply' in capsys.readouterr().err


def _square(job):
    return {'n': job[0] ** 2}


class _Counted:
    """A worker that notes each job it runs in a file (the pool's workers are processes)."""

    def __init__(self, path):
        self.path = path

    def __call__(self, job):
        with open(self.path, 'a') as f:
            f.write(f'{job[0]}\n')
        return _square(job)


def test_quick_planner_bench_times_eager_and_torchscript_steps(capsys):
    assert cli.main(['bench', 'planner', '--quick']) == 0
    out = capsys.readouterr().out
    for what in ('step', 'step_new_map'):
        for torchscript in (False, True):
            assert f'what={what}  torchscript={torchscript}' in out
    assert 'median_ms=nan' not in out


def _dispositions(job):
    return {name: str(signal.getsignal(getattr(signal, name))) for name in ('SIGINT', 'SIGTERM', 'SIGHUP')}


def test_pool_workers_leave_the_stop_to_the_parent_and_end_on_its_terminate():
    with interrupted_by_signals():
        results = run_jobs([(1,), (2,)], _dispositions, 'test', processes=2)
    for seen in results:
        assert seen == {'SIGINT': str(signal.SIG_IGN), 'SIGTERM': str(signal.SIG_DFL), 'SIGHUP': str(signal.SIG_IGN)}
