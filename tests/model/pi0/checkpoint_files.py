"""Writing a pi0 checkpoint file and reading it back, shared by the checkpoint tests."""

from selvla.model.pi0 import LEROBOT, load_pi0, save_pi0


def saved(model, tmp_path, kind=LEROBOT):
    """`model` written to tmp_path in layout `kind`; the file's path."""
    path = tmp_path / f"{kind}.safetensors"
    save_pi0(model, path, kind)
    return path


def reload(path, config, **kwargs):
    """The model in `path`, with the sizes no file tells (horizon, vision heads) of `config`."""
    return load_pi0(path, horizon=config.horizon, vision_heads=config.vision_heads, **kwargs)
