"""Stable Diffusion XL with the LCM-LoRA (paper Sect. III-E), from local folders only.

`imagination: {backend: diffusion, model: /path/sdxl, lora: /path/lcm-lora-sdxl}`: the model
folder is a diffusers `StableDiffusionXLPipeline` saved with `save_pretrained` (or the
`stabilityai/stable-diffusion-xl-base-1.0` snapshot); the LoRA folder holds the
`latent-consistency/lcm-lora-sdxl` weights. Nothing is downloaded (local_files_only). torch and
diffusers are imported here only.

A batch draws `candidates` images; the number of inference steps grows by `step_increment` per
image (paper Fig. 8). Guidance above 1 turns classifier-free guidance on, and with it the
negative prompt (at guidance <= 1, as the authors ran LCM, the negative prompt does nothing).
Generated images carry no depth; perception reads them as a flat table (see perception.observe).
"""

import cv2
import numpy as np

from rearrange_drake.imagination.candidate import Candidate
from rearrange_drake.imagination.prompts import load_database


class DiffusionError(ValueError):
    pass


class DiffusionImaginer:
    def __init__(self, spec, camera_spec=None):
        self.spec = spec
        self.camera_spec = camera_spec
        self.last_candidates: list[Candidate] = []
        try:
            import torch
            from diffusers import LCMScheduler, StableDiffusionXLPipeline
        except ImportError:
            raise DiffusionError("the diffusion backend needs torch and diffusers: pip install "
                                 "'rearrange-drake[diffusion]'") from None
        self._torch = torch
        try:
            pipe = StableDiffusionXLPipeline.from_pretrained(spec.model, local_files_only=True,
                                                             dtype=torch.float32)
        except (OSError, ValueError) as e:
            raise DiffusionError(f"{spec.model}: not a Stable Diffusion XL pipeline folder "
                                 f"({type(e).__name__}: {str(e).splitlines()[0][:120]})") from None
        pipe.scheduler = LCMScheduler.from_config(pipe.scheduler.config)
        if spec.lora:
            try:
                pipe.load_lora_weights(spec.lora, local_files_only=True)
                pipe.fuse_lora()
            except (OSError, ValueError) as e:
                raise DiffusionError(f"{spec.lora}: not loadable LoRA weights "
                                     f"({type(e).__name__})") from None
        pipe.set_progress_bar_config(disable=True)
        self.pipe = pipe.to(spec.device)

    def steps_for(self, k: int) -> int:
        return self.spec.steps + k * self.spec.step_increment

    def imagine(self, labels, prompts, rng, accept=None, anchors=None,
                group_anchors=None) -> list[Candidate]:
        negative = load_database(self.spec.prompts or None).negative
        width = self.camera_spec.width if self.camera_spec else 640
        height = self.camera_spec.height if self.camera_spec else 480
        out = []
        for k in range(self.spec.candidates):
            prompt = prompts[k % len(prompts)]
            generator = self._torch.Generator(device="cpu").manual_seed(int(rng.integers(2**31)))
            image = self.pipe(prompt=prompt, negative_prompt=negative,
                              num_inference_steps=self.steps_for(k),
                              guidance_scale=self.spec.guidance, height=self.spec.image_size,
                              width=self.spec.image_size, generator=generator,
                              output_type="np").images[0]
            rgb = (np.clip(image, 0, 1) * 255).astype(np.uint8)
            out.append(Candidate(fit_to_camera(rgb, width, height), None, prompt, None))
        self.last_candidates = out
        return out


def fit_to_camera(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    """A square generated image rescaled to the camera's aspect (centre crop, then resize), so
    that it lines up with the scene's image (paper Sect. III-E.3)."""
    h, w = rgb.shape[:2]
    target = width / height
    if w / h > target:
        cw = int(round(h * target))
        x0 = (w - cw) // 2
        rgb = rgb[:, x0:x0 + cw]
    else:
        ch = int(round(w / target))
        y0 = (h - ch) // 2
        rgb = rgb[y0:y0 + ch]
    return cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
