"""The node's parameters, the figure script and the benchmark rows.

The parameters are the dataclass, the declared ROS parameters and config/perception_params.yaml.
"""
import math
from pathlib import Path

import pytest
import rclpy
import yaml

from nmpcb_common.params import parameter_infos
from nmpcb_evaluation.bench.perception import run_bench
from nmpcb_evaluation.perception_figures import render
from nmpcb_perception.params import PerceptionParams

CONFIGS = [Path(__file__).resolve().parents[2] / 'config' / f'{name}.yaml' for name in ('sim_paper', 'robot_small')]
# Set per configuration to match its simulated sensor; every other value is the default.
SCENE_SPECIFIC = {'mount_x', 'range_noise', 'persistence_radius'}
FIELDS = {info.name: info.default for info in parameter_infos(PerceptionParams)}


def same(a, b):
    return math.isclose(a, b, rel_tol=1e-9) if isinstance(a, float) else a == b


@pytest.mark.parametrize('config', CONFIGS, ids=lambda p: p.stem)
def test_the_config_files_list_every_parameter_with_a_comment(config):
    text = config.read_text()
    section = yaml.safe_load(text)['scan_to_polygons']['ros__parameters']
    assert set(section) == set(FIELDS)
    for name, default in FIELDS.items():
        if name not in SCENE_SPECIFIC:
            assert same(section[name], default), name
    block = text[text.index('scan_to_polygons:'):].split('\n\n')[0]
    for line in block.splitlines():
        if line.startswith('    ') and ':' in line:
            assert '# ' in line, f'no comment: {line}'


def test_every_field_has_a_description():
    assert all(info.doc for info in parameter_infos(PerceptionParams))


def test_the_node_declares_every_parameter_with_its_default():
    from nmpcb_perception.perception_node import PerceptionNode
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = PerceptionNode(context=context)
        for name, default in FIELDS.items():
            assert same(node.get_parameter(name).value, default), name
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_the_render_script_draws_real_scans(tmp_path, real_data_paths):
    written = render(tmp_path, real_data_paths, sick_scans=(3,), hokuyo_scans=(3,))
    assert [p.name for p in written] == ['perception_sick_3.png', 'perception_sick_3_zoom.png',
                                         'perception_hokuyo_3.png']
    assert all(p.stat().st_size > 10_000 for p in written)


@pytest.mark.slow
def test_the_benchmark_gives_one_row_per_source_and_beam_count(real_data_paths):
    rows = run_bench(quick=True)
    assert {(r['source'], r['beams']) for r in rows} == {
        ('fr079_sick', 360), ('ccny_hokuyo', 681), ('sim_square', 360), ('sim_square', 720),
        ('sim_line', 360), ('sim_line', 720)}
    for row in rows:
        assert row['bench'] == 'perception' and row['runs'] > 0
        assert 0 < row['median_ms'] <= row['p95_ms'] <= row['max_ms']
        assert row['polygons_mean'] > 0
