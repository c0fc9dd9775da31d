"""The configs shipped with the package, found by their path inside ``configs/`` (light).

Tests, benchmarks and the demo name shipped configs through :func:`config_file`, which
imports nothing of the training stack.
"""

from __future__ import annotations

from pathlib import Path

#: The configs shipped inside the package, as mmdet3d ships its own (``mmdet3d/.mim/configs``):
#: a copy of the repository's ``configs/`` in a wheel, a link to it in a source checkout.
CONFIG_ROOT = Path(__file__).resolve().parent / '.mim' / 'configs'
#: The demo-size T-RadarNet with the paper's GGF, relative to `CONFIG_ROOT` (the repository's
#: ``configs/``): the reproduction that ``benchmarks/grounding.py`` trains as ``t-radarnet``.
DEMO_CONFIG = (
    'demo/t-radarnet_pillar032_second_dfpn_ggf_minilm_1xb4-cosine-400iter_talk2radar-radar5.py'
)
#: The same detector with Place-Gated Fusion: ``t2r demo --fusion pgf``.
PGF_DEMO_CONFIG = (
    'demo/t-radarnet_pillar032_second_dfpn_pgf_minilm_1xb4-cosine-400iter_talk2radar-radar5.py'
)

#: GGF plus the Prompt Heatmap Prior on the head: ``t2r demo --fusion ggf-php``.
PHP_DEMO_CONFIG = (
    'demo/t-radarnet_pillar032_second_dfpn_ggf-php_minilm_1xb4-cosine-400iter_talk2radar-radar5.py'
)

#: ... with the motion term through a per-cell network, the replay ranking place and motion and
#: every object of the frame a distractor: ``t2r demo --fusion ggf-php-replay``.
PHP_REPLAY_DEMO_CONFIG = (
    'demo/t-radarnet_pillar032_second_dfpn_ggf-php-replay_minilm_1xb4-cosine-400iter_'
    'talk2radar-radar5.py'
)


def config_file(rel: str) -> Path:
    """A shipped config by its path inside ``configs/``, e.g. `DEMO_CONFIG`.

    Found in the installed package (``t2r_plugin/.mim/configs``), so no source checkout is
    needed; an editable install sees the checkout's ``configs/`` there.

    Raises:
        FileNotFoundError: No such config in the package.
    """
    path = CONFIG_ROOT / rel
    if not path.is_file():
        raise FileNotFoundError(
            f'{path}: no such config in the installed t2r-plugin (its '
            f'configs are in {CONFIG_ROOT}; reinstall with `pip install .`)'
        )
    return path
