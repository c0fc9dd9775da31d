"""The README's benchmark table is what benchmarks/readme_table.py makes of the kept JSON."""

import importlib.util
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def load_script():
    spec = importlib.util.spec_from_file_location(
        'readme_table', REPO / 'benchmarks' / 'readme_table.py'
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_readme_table_regenerates_from_the_kept_json():
    script = load_script()
    kept = REPO / 'benchmarks' / 'readme_results'
    assert sorted(p.name for p in kept.glob('*.json')), 'no kept benchmark JSON'
    readme = (REPO / 'README.md').read_text()
    assert script.readme_block(readme) == script.table(kept)


def test_rows_come_from_the_json_and_missing_ones_are_left_out(tmp_path):
    script = load_script()
    kept = REPO / 'benchmarks' / 'readme_results'
    metric = json.loads((kept / 'metric_speed.json').read_text())
    metric['speedup_vs_devkit_second'] = 12345.0
    (tmp_path / 'metric_speed.json').write_text(json.dumps(metric))
    table = script.table(tmp_path)
    assert len(table.splitlines()) == 3 and '12345×' in table
    with pytest.raises(SystemExit, match='no benchmark JSON'):
        script.table(tmp_path / 'empty')
    text = script.replace_block(f'a\n{script.START}\nold\n{script.END}\nb', 'new', 'x')
    assert text == f'a\n{script.START}\nnew\n{script.END}\nb'
