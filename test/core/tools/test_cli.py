"""The ``psomdp`` command, as an installed console script and in-process through main(argv)."""

from __future__ import annotations

from pathlib import Path
import re
import signal
import subprocess
import sys
import time

from common import MAPS_DIRECTORY
import numpy as np
from PIL import Image
from psomdp_core.files.policy_io import load_policy
from psomdp_core.maps.gridworld import load_map
from psomdp_core.tools import cli
from psomdp_core.tools.cli import main
import pytest

MAPS = MAPS_DIRECTORY
ROVER = str(MAPS / 'rover_4x7.yaml')
PSOMDP_SCRIPT = Path(sys.executable).with_name('psomdp')


def run(capsys, *argv: str):
    """(exit status, stdout, stderr) of main(argv)."""
    status = main(list(argv))
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def table(output: str) -> dict:
    """{header: column of floats} of the state table that ends ``output``."""
    lines = output.splitlines()
    start = next(index for index, line in enumerate(lines) if line.startswith('state '))
    headers = [header for header in lines[start].split('  ')[1:] if header.strip()]
    rows = [line.split()[-len(headers):] for line in lines[start + 1:]]
    return {
        header.strip(): np.array([float(row[column]) for row in rows])
        for column, header in enumerate(headers)
    }


def test_console_script_solves_and_writes_the_policy(tmp_path):
    out = tmp_path / 'policy.npz'
    result = subprocess.run(
        [str(PSOMDP_SCRIPT), 'solve', ROVER, '--kappa', '2', '--out', str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stderr == ''
    lines = result.stdout.splitlines()
    assert lines[0] == 'rover_4x7: 24 states, 5 actions, kappa 2, discount 0.95'
    assert lines[1].startswith('start (3,0) at (0.5, 0.5) m: U* = ')
    assert lines[2] == 'plan: E E'
    assert lines[3].startswith('solver: branch and bound, ') and 'error bound' in lines[3]
    assert lines[4] == f'policy written to {out}'
    world = load_map(ROVER, kappa=2)
    policy = load_policy(out, world.model)
    np.testing.assert_array_equal(policy.cells, world.cells)
    assert float(lines[1].split('= ')[1]) == pytest.approx(
        policy.values[world.start_state], abs=1e-6
    )


def test_console_script_reports_a_bad_file_in_one_line(tmp_path):
    missing = tmp_path / 'absent.yaml'
    result = subprocess.run(
        [str(PSOMDP_SCRIPT), 'solve', str(missing)], capture_output=True, text=True, check=False
    )
    assert result.returncode != 0
    assert result.stderr == f'psomdp: error: No such file or directory: {missing}\n'
    assert result.stdout == ''


def test_naive_and_branch_and_bound_agree(capsys):
    outputs = [
        run(capsys, 'solve', ROVER, '--kappa', '3', '--method', method)[1]
        for method in ('naive', 'bnb')
    ]
    values = [float(output.splitlines()[1].split('= ')[1]) for output in outputs]
    assert values[0] == pytest.approx(values[1], abs=1e-6)
    assert 'solver: naive policy_iteration' in outputs[0]


def test_discount_flag_overrides_the_file(capsys):
    status, out, _ = run(capsys, 'solve', ROVER, '--kappa', '2', '--discount', '0.5')
    assert status == 0
    assert out.splitlines()[0].endswith('kappa 2, discount 0.5')


def test_bounds_table_brackets_the_optimum(capsys):
    status, out, err = run(capsys, 'bounds', ROVER, '--kappa', '3')
    assert (status, err) == (0, '')
    columns = table(out)
    assert list(columns) == [
        'U*',
        'UB B={1}',
        'UB B={1,2}',
        'LB dilatory tau=1',
        'LB dilatory tau=2',
    ]
    optimum = columns['U*']
    for header, values in columns.items():
        if header.startswith('UB'):
            assert np.all(values >= optimum - 1e-3), header
        if header.startswith('LB'):
            assert np.all(values <= optimum + 1e-3), header
    assert '(3,0) [start]' in out and '(0,6) [goal]' in out
    assert len(optimum) == 24


def test_bounds_with_divisors_and_chosen_checkin_times(capsys):
    status, out, _ = run(capsys, 'bounds', ROVER, '--kappa', '4', '--checkin-times', '1,3')
    assert status == 0
    assert list(table(out))[:4] == ['U*', 'UB B={1}', 'UB B={2}', 'UB B={1,3}']


def test_bounds_of_a_model_without_noop(capsys, tmp_path):
    path = tmp_path / 'chain.npz'
    transitions = np.array([[[0.5, 0.5], [0.0, 1.0]], [[0.0, 1.0], [1.0, 0.0]]])
    np.savez(path, T=transitions, R=np.array([[1.0, 0.0], [0.0, 2.0]]), kappa=2, discount=0.9)
    status, out, _ = run(capsys, 'bounds', str(path))
    assert status == 0
    assert 'no dilatory lower bounds: the model has no no-op action' in out
    assert list(table(out)) == ['U*', 'UB B={1}']
    assert out.splitlines()[0] == 'chain.npz: 2 states, 2 actions, kappa 2, discount 0.9'


def test_voi_values_order(capsys):
    status, out, _ = run(capsys, 'voi', ROVER, '--kappa', '3', '--tau', '2')
    assert status == 0
    columns = table(out)
    assert list(columns) == ['U*', 'unannounced tau=2', 'announced tau=2']
    # Lemmas 1 and 3: U* ≤ unannounced bonus ≤ announced extra check-in (to the printed precision).
    assert np.all(columns['unannounced tau=2'] >= columns['U*'] - 1e-3)
    assert np.all(columns['announced tau=2'] >= columns['unannounced tau=2'] - 1e-3)


@pytest.mark.parametrize('kappas, expected', [('1..3', [1, 2, 3]), ('2,3', [2, 3]), ('2', [2])])
def test_sweep_solves_each_kappa(capsys, kappas, expected):
    status, out, _ = run(capsys, 'sweep', ROVER, '--kappa', kappas)
    assert status == 0
    lines = out.splitlines()
    assert lines[0] == 'rover_4x7: 24 states, 5 actions, discount 0.95'
    assert lines[2].split() == ['kappa', 'U*(start)', 'seconds', 'plan']
    rows = [line.split() for line in lines[3:]]
    assert [int(row[0]) for row in rows] == expected
    assert [len(row) - 3 for row in rows] == expected  # each plan has κ actions


@pytest.mark.parametrize(
    'argv, message',
    [
        ([], 'the following arguments are required: COMMAND'),
        (['launch'], "argument COMMAND: invalid choice: 'launch'"),
        (['solve'], 'the following arguments are required: MAP_OR_MODEL'),
        (['solve', ROVER, '--kappa', '0'], 'kappa must be a positive integer, got 0'),
        (['solve', ROVER, '--kappa', 'two'], "argument --kappa: invalid int value: 'two'"),
        (['solve', ROVER, '--discount', '1.5'], r'discount must lie in [0, 1), got 1.5'),
        (['solve', ROVER, '--method', 'magic'], "argument --method: invalid choice: 'magic'"),
        (
            ['solve', ROVER, '--out', '/nonexistent/policy.npz'],
            'cannot write /nonexistent/policy.npz: its directory',
        ),
        (['solve', 'README.md'], "README.md: unknown problem file type '.md'"),
        (['solve', 'config'], 'config: not a regular file (a directory)'),
        (['solve', ROVER, '--out', ''], "argument --out: expected a file name, got ''"),
        (['plot', ROVER, '--out', ''], "argument --out: expected a file name, got ''"),
        (['voi', ROVER, '--kappa', '3'], 'the following arguments are required: --tau'),
        (
            ['voi', ROVER, '--kappa', '3', '--tau', '3'],
            'tau must be an integer in 1..2 for kappa 3, got 3',
        ),
        (
            ['bounds', ROVER, '--kappa', '4', '--checkin-times', '3'],
            'B = {3} is not composable for kappa 4',
        ),
        (
            ['bounds', ROVER, '--checkin-times', 'a,b'],
            'argument --checkin-times: expected comma-separated integers',
        ),
        (['sweep', ROVER], 'the following arguments are required: --kappa'),
        (['sweep', ROVER, '--kappa', '3..1'], "argument --kappa: the range '3..1' is empty"),
        (
            ['sweep', ROVER, '--kappa', '1..x'],
            "argument --kappa: expected a range A..B of integers, got '1..x'",
        ),
        (
            ['sweep', ROVER, '--kappa', '2,x'],
            "argument --kappa: expected comma-separated integers, got '2,x'",
        ),
        (['sweep', ROVER, '--kappa', '0..2'], 'kappa must be a positive integer, got 0'),
        (
            ['solve', ROVER, '--discount', 'high'],
            "argument --discount: invalid float value: 'high'",
        ),
        (['solve', ROVER, '--discount', 'nan'], 'discount must lie in [0, 1), got nan'),
        (
            ['solve', ROVER, '--kappa', '1000000000'],
            'sequences of 1000000000 actions over 5 actions do not fit',
        ),
        (
            ['bounds', ROVER, '--kappa', '100000'],
            'sequences of 100000 actions over 5 actions do not fit',
        ),
        (['voi', ROVER, '--kappa', '10000000', '--tau', '2'], 'sequences of 10000000 actions'),
        (
            ['sweep', ROVER, '--kappa', '1..1000000000'],
            'sequences of 1000000000 actions over 5 actions do not fit',
        ),
        (
            ['sweep', ROVER, '--kappa', '2,0'],
            'argument --kappa: kappa must be a positive integer, got 0',
        ),
        (['solve', ROVER, '--out', '/dev/null'], 'cannot write /dev/null: not a regular file'),
        (['solve', ROVER, '--out', str(MAPS)], f'cannot write {MAPS}: not a regular file'),
    ],
)
def test_bad_arguments_give_one_error_line(capsys, argv, message):
    status, out, err = run(capsys, *argv)
    assert status != 0
    assert out == ''
    assert err.count('\n') == 1 and err.startswith('psomdp: error: ')
    assert message in err


@pytest.mark.parametrize(
    'name, content, message',
    [
        ('broken.yaml', 'name: [unclosed\n', 'broken.yaml: not valid YAML'),
        ('short.yaml', 'name: short\n', 'short.yaml: missing key(s) in the map: cell_size'),
        ('model.npz', 'not a zip', 'model.npz: not a .npz archive'),
    ],
)
def test_bad_files_give_one_error_line(capsys, tmp_path, name, content, message):
    path = tmp_path / name
    path.write_text(content, encoding='utf-8')
    status, out, err = run(capsys, 'solve', str(path))
    assert status != 0 and out == ''
    assert err.count('\n') == 1 and err.startswith('psomdp: error: ') and message in err


def test_model_archive_without_kappa_needs_the_flag(capsys, tmp_path):
    path = tmp_path / 'bare.npz'
    np.savez(path, T=np.array([np.eye(2)]), R=np.zeros((2, 1)), discount=0.9)
    status, _, err = run(capsys, 'solve', str(path))
    assert status != 0 and "no 'kappa' or 'checkin_schedule' in the file and none given" in err
    status, out, _ = run(capsys, 'solve', str(path), '--kappa', '2')
    assert status == 0 and 'plan: a0 a0' in out
    status, out, _ = run(capsys, 'solve', str(path), '--schedule', '3,1')
    assert status == 0 and 'phase 0: U* = 0.000000' in out and 'plan: a0 a0 a0' in out


def test_sweep_prints_each_row_as_it_is_solved_and_keeps_them_when_a_later_kappa_fails(
    capsys, monkeypatch
):
    import psomdp_core.tools.cli as cli

    solved = []
    real = cli.timed_solve

    def solve_until_three(arguments, model, solver=None):
        if model.kappa == 3:
            printed = capsys.readouterr().out  # what the user had seen before the failing solve
            solved.append(printed)
            raise MemoryError
        return real(arguments, model, solver)

    monkeypatch.setattr(cli, 'timed_solve', solve_until_three)
    status, out, err = run(capsys, 'sweep', ROVER, '--kappa', '1..5')
    rows = [line.split()[0] for line in solved[0].splitlines()[3:]]
    assert rows == ['1', '2'] and out == ''
    assert status != 0 and err.count('\n') == 1 and err.startswith('psomdp: error: out of memory')


def test_workers_choose_the_search_processes_and_are_checked(capsys):
    status, out, _ = run(capsys, 'solve', ROVER, '--workers', '2')
    assert status == 0 and 'U* = ' in out
    for arguments, message in (
        (['--workers', '0'], 'workers must be an integer >= 1, got 0'),
        (['--method', 'naive', '--workers', '2'], '--workers is for --method bnb, not naive'),
    ):
        for command in (['solve', ROVER], ['sweep', ROVER, '--kappa', '2..3']):
            status, out, err = run(capsys, *command, *arguments)
            # sweep printed its header first
            assert status != 0 and out == '' and err == f'psomdp: error: {message}\n'


def test_cluster_solves_on_a_dask_scheduler_as_on_one_process(
    capsys, tmp_path, local_dask_cluster
):
    searched = local_dask_cluster.finished_tasks('search_block')
    policies = {}
    for name, arguments in (
        ('cluster', ['--cluster', local_dask_cluster.address]),
        ('single', ['--workers', '1']),
    ):
        policies[name] = tmp_path / f'{name}.npz'
        status, out, _ = run(capsys, 'solve', ROVER, *arguments, '--out', str(policies[name]))
        assert status == 0 and 'U* = ' in out
    assert local_dask_cluster.finished_tasks('search_block') > searched
    on_cluster, single = (load_policy(policies[name]) for name in ('cluster', 'single'))
    np.testing.assert_array_equal(on_cluster.values, single.values)
    np.testing.assert_array_equal(on_cluster.plans, single.plans)


@pytest.mark.parametrize(
    'arguments, message',
    [
        (
            ['--cluster', 'HOST'],
            'argument --cluster: --cluster must be a Dask scheduler address such as '
            "tcp://HOST:8786, got 'HOST': missing port number in address 'HOST'",
        ),
        (
            ['--method', 'naive', '--cluster', 'tcp://HOST:8786'],
            '--cluster is for --method bnb, not naive',
        ),
    ],
)
def test_cluster_is_checked_before_any_work(capsys, arguments, message):
    pytest.importorskip('distributed')
    status, out, err = run(capsys, 'solve', ROVER, *arguments)
    assert status != 0 and out == '' and err == f'psomdp: error: {message}\n'


def test_cluster_without_dask_is_one_error_line(capsys, monkeypatch):
    for module in ('distributed', 'distributed.comm.addressing'):
        monkeypatch.setitem(sys.modules, module, None)  # as if it were not installed
    status, out, err = run(capsys, 'solve', ROVER, '--cluster', 'tcp://HOST:8786')
    assert status != 0 and out == '' and err.count('\n') == 1
    assert err.startswith("psomdp: error: --cluster 'tcp://HOST:8786' needs Dask: install")


def test_out_is_checked_before_the_solve(capsys, monkeypatch):
    import psomdp_core.tools.cli as cli

    def no_solve(*_):
        raise AssertionError('solved before checking --out')

    monkeypatch.setattr(cli, 'timed_solve', no_solve)
    for target in ['/dev/full', '/nonexistent/policy.npz']:
        status, out, err = run(capsys, 'solve', ROVER, '--out', target)
        assert (
            status != 0 and out == '' and err.startswith(f'psomdp: error: cannot write {target}')
        )
    assert Path('/dev/full').is_char_device()


def test_a_map_without_a_goal_warns(capsys, tmp_path):
    text = (MAPS / 'rover_4x7.yaml').read_text().replace('G', '.')
    path = tmp_path / 'no_goal.yaml'
    path.write_text(text)
    status, out, err = run(capsys, 'solve', str(path), '--kappa', '2')
    assert status == 0 and 'U* = ' in out
    assert (
        err == "psomdp: warning: map 'rover_4x7' has no goal cell "
        "'G': nothing rewards reaching anywhere\n"
    )


def test_quiet_solve_writes_nothing_on_stderr(capsys):
    status, out, err = run(capsys, 'solve', ROVER, '--kappa', '4', '--quiet')
    assert status == 0 and 'U* =' in out and err == ''


def test_running_out_of_memory_is_one_error_line(capsys, monkeypatch):
    def exhausted(*arguments, **keywords):
        raise MemoryError

    monkeypatch.setattr('psomdp_core.tools.cli.solve', exhausted)
    status, out, err = run(capsys, 'solve', ROVER, '--kappa', '4')
    assert status != 0 and out == ''
    assert err.count('\n') == 1 and err.startswith('psomdp: error: out of memory')


def test_plot_draws_the_solved_policy(capsys, tmp_path):
    out = tmp_path / 'plan.png'
    status, output, error = run(capsys, 'plot', ROVER, '--kappa', '3', '--out', str(out))
    assert (status, error) == (0, '')
    assert output.splitlines()[0] == 'rover_4x7: 24 states, 5 actions, kappa 3, discount 0.95'
    assert output.splitlines()[1].endswith(f'plot written to {out}')
    assert out.read_bytes().startswith(b'\x89PNG')


@pytest.mark.parametrize(
    'arguments, message',
    [
        (
            ['--out', 'missing/plan.png'],
            'cannot write missing/plan.png: its directory does not exist',
        ),
        ([], 'the following arguments are required: --out'),
        (['--out', '/dev/full'], 'cannot write /dev/full: not a regular file'),
        (['--out', str(MAPS)], f'cannot write {MAPS}: not a regular file'),
    ],
)
def test_plot_bad_arguments_give_one_error_line(capsys, arguments, message):
    status, output, error = run(capsys, 'plot', ROVER, *arguments)
    assert status != 0 and output == ''
    assert error == f'psomdp: error: {message}\n'


def test_plot_needs_a_map(capsys, tmp_path):
    archive = tmp_path / 'model.npz'
    np.savez(archive, T=np.ones((1, 1, 1)), R=np.zeros((1, 1)), kappa=1, discount=0.5)
    status, _, error = run(capsys, 'plot', str(archive), '--out', str(tmp_path / 'plan.png'))
    assert status != 0
    expected = f'plot needs a map file (.yaml/.yml), got the model archive {archive}'
    assert error == f'psomdp: error: {expected}\n'


def test_plot_checks_its_output_before_the_solve(capsys, monkeypatch, tmp_path):
    import psomdp_core.tools.cli as cli

    def no_solve(*_):
        raise AssertionError('solved before checking --out')

    monkeypatch.setattr(cli, 'timed_solve', no_solve)
    for target, suffix in ((tmp_path / 'plan.txt', 'txt'), (tmp_path / 'plan', 'none')):
        status, output, error = run(capsys, 'plot', ROVER, '--out', str(target))
        assert status != 0 and output == '' and error.count('\n') == 1
        assert error.startswith(f'psomdp: error: cannot write {target}: the suffix must name an')
        assert '.png' in error and error.endswith(f", got '{suffix}'\n")
        assert not any(tmp_path.iterdir())  # nothing written, not even plan.png


@pytest.fixture()
def crater_copy(tmp_path):
    """Copy crater_field with a PNG occupancy image; return (map file, nav2 YAML, image)."""
    (tmp_path / 'occupancy').mkdir()
    image = tmp_path / 'occupancy' / 'crater_field.png'
    Image.open(MAPS / 'occupancy' / 'crater_field.pgm').save(image)
    nav2 = tmp_path / 'occupancy' / 'crater_field.yaml'
    text = (MAPS / 'occupancy' / 'crater_field.yaml').read_text(encoding='utf-8')
    nav2.write_text(text.replace('crater_field.pgm', 'crater_field.png'), encoding='utf-8')
    path = tmp_path / 'crater_field.yaml'
    path.write_text((MAPS / 'crater_field.yaml').read_text(encoding='utf-8'), encoding='utf-8')
    return path, nav2, image


@pytest.mark.parametrize('which', ['map', 'map_server YAML', 'image', 'symlink to the image'])
def test_plot_never_writes_over_its_own_map(capsys, tmp_path, crater_copy, which):
    path, nav2, image = crater_copy
    link = tmp_path / 'plan.png'
    link.symlink_to(image)
    out = {'map': path, 'map_server YAML': nav2, 'image': image, 'symlink to the image': link}
    before = {source: source.read_bytes() for source in crater_copy}
    status, output, error = run(
        capsys, 'plot', str(path), '--kappa', '2', '--out', str(out[which]), '--quiet'
    )
    assert status != 0 and output == '' and error.count('\n') == 1
    if which in ('map', 'map_server YAML'):  # refused by their suffix already
        assert 'the suffix must name an' in error
    else:
        assert error == (
            f'psomdp: error: cannot write {out[which]}: it is the input file {image}\n'
        )
    assert {source: source.read_bytes() for source in crater_copy} == before


@pytest.mark.parametrize('suffix', ['.npz', '.yaml'])
def test_solve_never_writes_over_its_own_problem(capsys, tmp_path, suffix):
    path = tmp_path / f'problem{suffix}'
    if suffix == '.npz':
        np.savez(path, T=np.ones((1, 1, 1)), R=np.zeros((1, 1)), kappa=1, discount=0.5)
    else:
        path.write_bytes((MAPS / 'rover_4x7.yaml').read_bytes())
    before = path.read_bytes()
    status, output, error = run(capsys, 'solve', str(path), '--out', str(path))
    assert status != 0 and output == ''
    assert error == f'psomdp: error: cannot write {path}: it is the input file {path}\n'
    assert path.read_bytes() == before


@pytest.mark.parametrize(
    'change, message',
    [
        (
            ('goal: [4.25, 1.25]', 'goal: [1.0e+308, 0.0]'),
            r'goal \(1e\+308, 0\) m is outside the 10x20 grid '
            r'\(x in \[-5, 5\), y in \[-2.5, 2.5\) m\)',
        ),
        (
            ('cell_size: 0.5 ', 'cell_size: 50000.0 '),
            r'cell_size 50000.0 m is 1e\+06 pixels of the map resolution 0.05 m, more than the '
            r"200 pixels of the map's longer side",
        ),
        (
            ('resolution: 0.05', 'resolution: 1.0e-300'),
            r'cell_size 0.5 m is 5e\+299 pixels of the map resolution 1e-300 m',
        ),
        (
            ('origin: [-5.0, -2.5, 0.0]', 'origin: [1.0e+308, -2.5, 0.0]'),
            r'origin 1e\+308 m is beyond the ±1e\+09 m a map may reach',
        ),
    ],
)
def test_hostile_map_values_give_one_line_naming_the_value_and_the_limit(
    capsys, crater_copy, change, message
):
    path, nav2, _ = crater_copy
    for source in (path, nav2):
        source.write_text(source.read_text(encoding='utf-8').replace(*change), encoding='utf-8')
    status, output, error = run(capsys, 'solve', str(path))
    assert status != 0 and output == '' and error.count('\n') == 1
    assert re.search(message, error), error


def test_map_server_numbers_without_a_dot_are_read_as_map_server_reads_them(capsys, crater_copy):
    path, nav2, _ = crater_copy
    text = nav2.read_text(encoding='utf-8').replace('resolution: 0.05', 'resolution: 5e-2')
    nav2.write_text(text.replace('[-5.0, -2.5, 0.0]', '[-5.0, -2.5, 1e-12]'), encoding='utf-8')
    status, output, error = run(capsys, 'solve', str(path), '--kappa', '2', '--quiet')
    assert (status, error) == (0, '') and output.startswith('crater_field: 135 states')


@pytest.mark.parametrize('which', ['map', 'model'])
def test_a_problem_file_that_is_a_device_is_one_line(capsys, tmp_path, which):
    link = tmp_path / ('map.yaml' if which == 'map' else 'model.npz')
    link.symlink_to('/dev/zero')
    status, output, error = run(capsys, 'solve', str(link))
    assert status != 0 and output == ''
    assert error == (
        f'psomdp: error: {link}: not a regular file (a character device, /dev/zero behind a '
        'symlink)\n'
    )


def test_solve_with_a_schedule_prints_phase_0_and_writes_every_phase(capsys, tmp_path):
    out = tmp_path / 'policy.npz'
    status, output, error = run(
        capsys, 'solve', ROVER, '--schedule', '2,3', '--method', 'naive', '--out', str(out)
    )
    assert (status, error) == (0, '')
    lines = output.splitlines()
    assert lines[0] == 'rover_4x7: 24 states, 5 actions, checkin_schedule [2, 3], discount 0.95'
    assert lines[1].startswith('start (3,0) at (0.5, 0.5) m, phase 0: U* = ')
    assert len(lines[2].split()) == 1 + 2  # 'plan:' and the two actions of phase 0
    world = load_map(MAPS / 'rover_4x7.yaml', schedule=[2, 3])
    policy = load_policy(out, world.model)
    assert policy.schedule == (2, 3)
    start_value = policy.phase_values[0, world.start_state]
    assert float(lines[1].split()[-1]) == pytest.approx(start_value, abs=1e-6)


def simulate_result(output: str) -> dict:
    """{key: float} of simulate's first line, ``return=… ci95=… loss=…%``."""
    first = output.splitlines()[0]
    fields = dict(field.split('=') for field in first.split())
    assert list(fields) == ['return', 'ci95', 'loss'] and fields['loss'].endswith('%')
    return {key: float(value.rstrip('%')) for key, value in fields.items()}


def test_simulate_prints_the_mean_return_its_half_width_and_the_loss(capsys):
    argv = ['simulate', ROVER, '--kappa', '4', '--episodes', '300', '--seed', '2']
    results = {}
    for mode in ('continue', 'wait'):
        for probability in ('0', '0.3'):
            status, out, err = run(
                capsys, *argv, '--miss-probability', probability, '--on-missed-pass', mode
            )
            assert status == 0 and err == ''
            results[mode, probability] = result = simulate_result(out)
            details = dict(field.split('=') for field in out.splitlines()[1].split())
            optimum = float(details['U*(start)'])
            assert result['loss'] == pytest.approx(
                (optimum - result['return']) / optimum * 100, abs=0.01
            )
            assert abs(result['return'] - optimum) < 4 * result['ci95'] or probability != '0'
            assert int(details['goal_reached']) == 300
            assert (int(details['passes_missed']) > 0) == (probability != '0')
            assert (int(details['dilatory_ticks']) > 0) == (mode == 'wait' and probability != '0')
    assert results['continue', '0'] == results['wait', '0']
    assert results['continue', '0.3']['return'] > results['wait', '0.3']['return']


def test_simulate_warns_when_episodes_cut_off_at_max_ticks_can_bias_the_mean(capsys):
    """Episodes cut off at --max-ticks lack their rest: rover_6x11, κ 6, 20 ticks: 33 % low."""
    argv = ['simulate', ROVER, '--kappa', '4', '--episodes', '300', '--seed', '2']
    status, out, err = run(capsys, *argv, '--max-ticks', '12')
    details = dict(field.split('=') for field in out.splitlines()[1].split())
    truncated = int(details['truncated'])
    assert status == 0 and truncated == 300 - int(details['goal_reached']) > 0
    assert err.startswith(f'psomdp: warning: {truncated} of 300 episodes reached --max-ticks 12')
    assert 'raise --max-ticks' in err
    status, out, err = run(capsys, *argv)
    assert status == 0 and err == '' and ' truncated=0 ' in out


@pytest.mark.parametrize('ending', [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_end_a_command_as_ctrl_c_does(tmp_path, ending):
    """They killed the command outright: no status of its own, no line (and orphaned workers)."""
    command = subprocess.Popen(
        [str(PSOMDP_SCRIPT), 'simulate', ROVER, '--kappa', '4', '--episodes', '1000000000'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 60.0
    while not catches(command.pid, ending) and time.monotonic() < deadline:
        time.sleep(0.05)  # until its handler is in place: imports take a while
    command.send_signal(ending)
    out, err = command.communicate(timeout=60)
    assert command.returncode == 128 + ending
    assert err == f'psomdp: terminated ({signal.Signals(ending).name})\n' and out == ''


def test_a_command_started_under_nohup_keeps_ignoring_sighup():
    """The handler replaced nohup's ignored SIGHUP: a hangup ended the command with 129."""
    command = subprocess.Popen(
        [str(PSOMDP_SCRIPT), 'simulate', ROVER, '--kappa', '4', '--episodes', '1000000000'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN),
    )
    deadline = time.monotonic() + 60.0
    while not catches(command.pid, signal.SIGTERM) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not catches(command.pid, signal.SIGHUP)
    command.send_signal(signal.SIGHUP)
    with pytest.raises(subprocess.TimeoutExpired):
        command.wait(timeout=1.0)
    command.send_signal(signal.SIGTERM)
    command.communicate(timeout=60)
    assert command.returncode == 128 + signal.SIGTERM


def catches(process: int, signal_number: int) -> bool:
    """Return whether ``process`` has a handler of its own for ``signal_number`` (Linux)."""
    with open(f'/proc/{process}/status') as status:
        fields = dict(line.split(':', 1) for line in status if ':' in line)
    return bool(int(fields['SigCgt'], 16) >> (signal_number - 1) & 1)


def test_simulate_of_a_start_worth_nothing_has_no_relative_loss(capsys):
    """At γ = 0 the rover map's start is worth 0: the loss is n/a, not nan%."""
    argv = ['simulate', ROVER, '--kappa', '4', '--discount', '0', '--episodes', '1']
    status, out, err = run(capsys, *argv)
    assert status == 0 and err == ''
    assert out.splitlines()[0] == 'return=0.0000 ci95=inf loss=n/a'


@pytest.mark.parametrize(
    'arguments, message',
    [
        (['--miss-probability', '1.5'], 'must be a probability in [0, 1], got 1.5'),
        (['--miss-probability', '-0.1'], '--miss-probability must be a probability in [0, 1]'),
        (['--miss-probability', 'nan'], 'must be a probability in [0, 1], got nan'),
        (['--miss-probability', 'often'], 'argument --miss-probability: invalid float value'),
        (['--episodes', '0'], '--episodes must be an integer >= 1, got 0'),
        (['--pass-delay', '-1'], '--pass-delay must be an integer >= 0, got -1'),
        (['--max-ticks', '0'], '--max-ticks must be an integer >= 1, got 0'),
        (['--seed', '-1'], '--seed must be an integer >= 0, got -1'),
        (['--checkin-grace', '4'], '--checkin-grace must be shorter than the shortest gap'),
        (['--on-missed-pass', 'hope'], "argument --on-missed-pass: invalid choice: 'hope'"),
        (['--kappa', '0'], 'kappa must be a positive integer, got 0'),
    ],
)
def test_simulate_bad_arguments_give_one_error_line(capsys, arguments, message):
    status, out, err = run(capsys, 'simulate', ROVER, '--kappa', '4', *arguments)
    assert status != 0 and out == ''
    assert err.count('\n') == 1 and err.startswith('psomdp: error: ')
    assert message in err


@pytest.mark.parametrize('case', ['grace', 'no noop'])
def test_simulate_refuses_what_it_cannot_run_before_it_solves(capsys, monkeypatch, tmp_path, case):
    """A grace of a whole gap, or a model without a no-op, was refused after a 66 s solve."""
    monkeypatch.setattr(cli, 'timed_solve', lambda *_: pytest.fail('solved before refusing'))
    if case == 'grace':
        argv, message = [ROVER, '--kappa', '4', '--checkin-grace', '4'], '--checkin-grace must be'
    else:
        path = tmp_path / 'model.npz'
        np.savez(path, T=np.array([np.eye(2)]), R=np.zeros((2, 1)), kappa=2, discount=0.9)
        argv, message = [str(path)], 'needs a model with a no-op action'
    status, out, err = run(capsys, 'simulate', *argv)
    assert status != 0 and out == '' and err.count('\n') == 1 and message in err


@pytest.mark.parametrize(
    'arguments, message',
    [
        (
            ['--schedule', '4,0,6'],
            'argument --schedule: --schedule must be a non-empty list of integers >= 1 (ticks '
            'between passes), got [4, 0, 6]: 0 is not one',
        ),
        (['--schedule', '4,-1'], 'got [4, -1]: -1 is not one'),
        (['--schedule', '4,x'], "--schedule: expected comma-separated integers, got '4,x'"),
        (['--schedule', '4.5'], "expected comma-separated integers, got '4.5'"),
        (['--schedule', ''], "expected comma-separated integers, got ''"),
        (['--schedule', '2,3', '--kappa', '3'], 'argument --kappa: not allowed with argument'),
    ],
)
@pytest.mark.parametrize('command', ['solve', 'plot', 'bounds', 'voi', 'simulate'])
def test_bad_schedules_are_one_error_line(capsys, tmp_path, command, arguments, message):
    extra = {'plot': ['--out', str(tmp_path / 'plan.png')], 'voi': ['--tau', '1']}
    status, output, error = run(capsys, command, ROVER, *arguments, *extra.get(command, []))
    assert status != 0 and output == '' and error.count('\n') == 1
    assert error.startswith('psomdp: error: ') and message in error


@pytest.mark.parametrize('command, extra', [('bounds', []), ('voi', ['--tau', '1'])])
def test_bounds_and_check_in_values_need_one_period(capsys, command, extra):
    status, _, error = run(capsys, command, ROVER, '--schedule', '2,3', *extra)
    assert status != 0
    assert f'{command} needs one check-in period (--kappa)' in error
    assert 'checkin_schedule [2, 3]' in error


def test_plot_draws_the_phase_it_is_asked_for(capsys, tmp_path):
    images = []
    for phase in ('0', '1'):
        out = tmp_path / f'phase{phase}.png'
        status, output, error = run(
            capsys, 'plot', ROVER, '--schedule', '1,3', '--phase', phase, '--out', str(out)
        )
        assert (status, error) == (0, '') and output.splitlines()[1].endswith(str(out))
        images.append(out.read_bytes())
    assert all(image.startswith(b'\x89PNG') for image in images) and images[0] != images[1]
    status, _, error = run(
        capsys, 'plot', ROVER, '--schedule', '1,3', '--phase', '2', '--out', str(out)
    )
    assert status != 0
    assert error == (
        'psomdp: error: --phase must lie in [0, 2) for the 2 phase(s) of checkin_schedule '
        '[1, 3], got 2\n'
    )
