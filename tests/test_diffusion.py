"""The diffusion imaginer on a tiny, randomly initialised SDXL pipeline built here from configs
(no download): it loads from a local folder, draws a batch with growing step counts, and its
images run on into selection."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
diffusers = pytest.importorskip("diffusers")
transformers = pytest.importorskip("transformers")

from rearrange_drake.imagination.diffusion import DiffusionError, DiffusionImaginer, fit_to_camera  # noqa: E402
from rearrange_drake.imagination.imagine import imagine_goal  # noqa: E402
from rearrange_drake.perception.observe import scene_reader  # noqa: E402
from rearrange_drake.perception.segmenters import GeometricSegmenter  # noqa: E402
from rearrange_drake.scenario import CameraSpec, ImaginationSpec  # noqa: E402


def _byte_vocab() -> dict:
    """CLIP's byte-level BPE alphabet (each byte as a printable character), plain and word-final,
    plus the two special tokens: enough for any prompt with no merges at all."""
    bs = list(range(ord("!"), ord("~") + 1)) + list(range(ord("¡"), ord("¬") + 1)) + \
        list(range(ord("®"), ord("ÿ") + 1))
    cs, n = bs[:], 0
    for b in range(256):
        if b not in bs:
            bs.append(b)
            cs.append(256 + n)
            n += 1
    chars = [chr(c) for c in cs]
    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for ch in chars:
        vocab[ch] = len(vocab)
    for ch in chars:
        vocab[ch + "</w>"] = len(vocab)
    return vocab


@pytest.fixture(scope="module")
def tiny_sdxl(tmp_path_factory):
    from diffusers import (AutoencoderKL, EulerDiscreteScheduler, StableDiffusionXLPipeline,
                           UNet2DConditionModel)
    from transformers import (CLIPTextConfig, CLIPTextModel, CLIPTextModelWithProjection,
                              CLIPTokenizer)
    folder = tmp_path_factory.mktemp("tiny_sdxl")
    torch.manual_seed(0)
    unet = UNet2DConditionModel(
        block_out_channels=(32, 64), layers_per_block=1, sample_size=16, in_channels=4,
        out_channels=4, down_block_types=("DownBlock2D", "CrossAttnDownBlock2D"),
        up_block_types=("CrossAttnUpBlock2D", "UpBlock2D"), attention_head_dim=(2, 4),
        use_linear_projection=True, addition_embed_type="text_time", addition_time_embed_dim=8,
        transformer_layers_per_block=(1, 1), projection_class_embeddings_input_dim=80,
        cross_attention_dim=64, norm_num_groups=1)
    vae = AutoencoderKL(block_out_channels=[32, 64], in_channels=3, out_channels=3,
                        down_block_types=["DownEncoderBlock2D"] * 2,
                        up_block_types=["UpDecoderBlock2D"] * 2, latent_channels=4,
                        sample_size=32, norm_num_groups=1)
    config = CLIPTextConfig(bos_token_id=0, eos_token_id=1, pad_token_id=1, hidden_size=32,
                            intermediate_size=37, num_attention_heads=4, num_hidden_layers=2,
                            vocab_size=600, hidden_act="gelu", projection_dim=32)
    vocab_file, merges_file = folder / "vocab.json", folder / "merges.txt"
    vocab_file.write_text(json.dumps(_byte_vocab()))
    merges_file.write_text("#version: 0.2\n")
    tokenizer = CLIPTokenizer(str(vocab_file), str(merges_file), model_max_length=77)
    pipe = StableDiffusionXLPipeline(
        vae=vae, text_encoder=CLIPTextModel(config),
        text_encoder_2=CLIPTextModelWithProjection(config), tokenizer=tokenizer,
        tokenizer_2=tokenizer, unet=unet, scheduler=EulerDiscreteScheduler(
            beta_start=0.00085, beta_end=0.012, beta_schedule="scaled_linear"))
    pipe.save_pretrained(folder / "pipeline")
    return folder / "pipeline"


def test_tiny_pipeline_draws_a_batch_with_growing_steps(tiny_sdxl):
    spec = ImaginationSpec(backend="diffusion", model=str(tiny_sdxl), candidates=3, steps=1,
                           step_increment=2, guidance=1.5, image_size=32)
    imaginer = DiffusionImaginer(spec, CameraSpec(width=64, height=48))
    assert [imaginer.steps_for(k) for k in range(3)] == [1, 3, 5]
    calls = []
    original = imaginer.pipe.__call__

    def spy(*args, **kwargs):
        calls.append((kwargs["num_inference_steps"], kwargs["negative_prompt"]))
        return original(*args, **kwargs)

    imaginer.pipe = type("Spy", (), {"__call__": staticmethod(spy)})()  # records, then runs
    candidates = imaginer.imagine(["fork", "knife"], ["one fork and one knife, top view"],
                                  np.random.default_rng(0))
    assert [c[0] for c in calls] == [1, 3, 5] and "overlap" in calls[0][1]
    for c in candidates:
        assert c.rgb.shape == (48, 64, 3) and c.rgb.dtype == np.uint8 and c.depth is None


def test_tiny_pipeline_runs_into_selection(tiny_sdxl):
    from rearrange_drake.scene import CameraModel, ObjectObservation, OrientedBox, SceneObservation
    from rearrange_drake.station import camera_pose
    from rearrange_drake.scenario import Scenario
    spec = ImaginationSpec(backend="diffusion", model=str(tiny_sdxl), candidates=2, steps=1,
                           step_increment=1, image_size=32)
    camera_spec = CameraSpec(width=64, height=48)
    imaginer = DiffusionImaginer(spec, camera_spec)
    X_WC = camera_pose(Scenario(camera=camera_spec)).GetAsMatrix4()
    camera = CameraModel(64, 48, 58.0, 58.0, 31.5, 23.5, X_WC)
    fork = ObjectObservation("fork", 0, None, OrientedBox((0, 0), (1, 1), 0), (0, 0), "up",
                             (0.0, 0.0), 0.76, 0.0, (0.0, 0.0), 0.0, (0.19, 0.026), 0.012,
                             True, 1.0)
    obs = SceneObservation((fork,), 1, 0.0, camera, 0.75)
    goal = imagine_goal(obs, imaginer, scene_reader(GeometricSegmenter()), spec,
                        np.random.default_rng(0))
    # Random weights draw noise: selection must judge every image and say there is no goal.
    assert len(goal.candidates) == 2 and not goal.valid
    assert all(c.category == "invalid" for c in goal.candidates)
    assert "no imagined scene" in goal.reason


def test_missing_model_folder_is_a_clear_error(tmp_path):
    spec = ImaginationSpec(backend="diffusion", model=str(tmp_path / "nothing"))
    with pytest.raises(DiffusionError, match="not a Stable Diffusion XL pipeline folder"):
        DiffusionImaginer(spec)


def test_fit_to_camera_keeps_the_aspect():
    square = np.zeros((100, 100, 3), np.uint8)
    square[:, 40:60] = 255
    out = fit_to_camera(square, 64, 48)
    assert out.shape == (48, 64, 3) and out[24, 32].max() == 255
