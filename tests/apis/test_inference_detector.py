"""mmdet3d's own inference API on a plugin checkpoint: ``init_model`` loads it (also without
data on disk), and ``inference_detector`` on a point file, which has no way to pass a prompt
(nor the sensor's point width), fails with one line naming the plugin's inferencer and
``t2r infer``. (On an array, mmdet3d swaps the config's first transform for its own
``LoadPointsFromDict``, which refuses the plugin loader's arguments before the model runs.)"""

import pytest
from mmdet3d.apis import inference_detector, init_model

import t2r_plugin.registration  # noqa: F401
from t2r_plugin.config_files import DEMO_CONFIG, config_file

CONFIG = str(config_file(DEMO_CONFIG))


@pytest.fixture(scope='module')
def model(checkpoint):
    # the config's data root does not exist here: init_model builds the test set lazily
    with pytest.warns(UserWarning, match='CPU'):
        return init_model(CONFIG, checkpoint, device='cpu')


def assert_names_the_plugin_route(message: str) -> None:
    assert '\n' not in message
    assert 'inference_detector passes no prompt' in message
    assert 'Talk2RadarInferencer(config, checkpoint)(points, prompts)' in message
    assert '`t2r infer CONFIG CHECKPOINT --points FILE --prompt TEXT`' in message


def test_init_model_loads_a_plugin_checkpoint(model):
    assert type(model).__name__ == 'TextConditionedCenterPoint'
    assert model.dataset_meta['classes'] == ('Pedestrian', 'Cyclist', 'Car')


def test_inference_detector_on_a_point_file_names_the_inferencer(model, synthetic_set):
    from pathlib import Path

    frame = sorted(Path(synthetic_set.frame_dir('velodyne')).iterdir())[0]
    with pytest.raises(ValueError) as err:
        inference_detector(model, str(frame))
    assert str(err.value).startswith(f'{frame}: no point width given; ')
    assert_names_the_plugin_route(str(err.value))
