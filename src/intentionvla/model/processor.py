"""Image-only Qwen2.5-VL processor and the chat layout shared by training and inference.

The stock `Qwen2_5_VLProcessor` insists on a video processor, which needs torchvision
(broken with the CPU torch here). Robot policies see still images only, so this
subclass drops the video slot; everything else (image-token expansion, the PIL image
processor, save/load) is transformers' own.
"""
from __future__ import annotations

from transformers import AutoProcessor, Qwen2_5_VLConfig
from transformers.models.qwen2_5_vl.processing_qwen2_5_vl import Qwen2_5_VLProcessor
from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil
from transformers.processing_utils import ProcessorMixin

from .tokenizer import IM_END, IM_START, IMAGE_PAD, VISION_END, VISION_START

PATCH_SIZE = 14
MERGE_SIZE = 2


class ImageOnlyQwenProcessor(Qwen2_5_VLProcessor):
    """`Qwen2_5_VLProcessor` without the video processor (no torchvision needed)."""

    def __init__(self, image_processor=None, tokenizer=None, chat_template=None, **kwargs):
        self.image_token = getattr(tokenizer, "image_token", None) or IMAGE_PAD
        self.video_token = getattr(tokenizer, "video_token", None) or "<|video_pad|>"
        self.image_token_id = tokenizer.convert_tokens_to_ids(self.image_token)
        self.video_token_id = tokenizer.convert_tokens_to_ids(self.video_token)
        ProcessorMixin.__init__(self, image_processor, tokenizer, chat_template=chat_template)


AutoProcessor.register(Qwen2_5_VLConfig, ImageOnlyQwenProcessor, exist_ok=True)


def build_image_processor(min_pixels: int, max_pixels: int) -> Qwen2VLImageProcessorPil:
    """Qwen2-VL image processor (PIL backend) resizing each image to min..max pixels.

    A 224x224 image with max_pixels = 168*168 becomes a 6x6 grid of merged tokens (36).
    """
    if not 0 < min_pixels <= max_pixels:
        raise ValueError(f"need 0 < min_pixels <= max_pixels, got {min_pixels}, {max_pixels}")
    return Qwen2VLImageProcessorPil(
        min_pixels=min_pixels, max_pixels=max_pixels, patch_size=PATCH_SIZE, merge_size=MERGE_SIZE
    )


def format_user_turn(user_text: str) -> str:
    """The Qwen chat prefix up to the assistant's answer: image, then the user text.

    `<|im_start|>user\\n<|vision_start|><|image_pad|><|vision_end|>{text}<|im_end|>\\n
    <|im_start|>assistant\\n`; the processor expands `<|image_pad|>` to the image's tokens.
    """
    return (
        f"{IM_START}user\n{VISION_START}{IMAGE_PAD}{VISION_END}{user_text}{IM_END}\n"
        f"{IM_START}assistant\n"
    )
