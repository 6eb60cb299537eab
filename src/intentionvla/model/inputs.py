"""Token layouts shared by training and inference (one place, so they cannot drift).

Every sequence is  [chat prefix with image; tail; (queries)]  where the chat prefix is
`format_user_turn(user_text)` (image first, then the user text, then the assistant
header) and the tail is tokenized on its own, exactly as greedy decoding produces it:

    stage 1 (lm):     prefix | target ids + <|im_end|>        labels on the tail only
    stage 2 (action): prefix | reasoning ids | N query slots  query_mask marks the slots

Batches are right-padded with <|endoftext|>; `attention_mask` is 1 on real tokens.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from PIL import Image

from .processor import ImageOnlyQwenProcessor, format_user_turn
from .tokenizer import IM_END, PAD_TOKEN

IGNORE_INDEX = -100


@dataclass
class PromptInputs:
    """One image + user text, processed: the chat prefix of every sequence."""

    input_ids: torch.Tensor  # (Lp,) long, image placeholders expanded
    pixel_values: torch.Tensor  # (num_patches, 1176)
    image_grid_thw: torch.Tensor  # (1, 3)


def check_image(image: np.ndarray | Image.Image) -> np.ndarray | Image.Image:
    """Accept an RGB uint8 (H, W, 3) array or a PIL image; raise ValueError otherwise."""
    if isinstance(image, Image.Image):
        return image.convert("RGB")
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy array or PIL image, got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be uint8 (H, W, 3) RGB, got {image.dtype} {image.shape}")
    return image


def check_free_text(tokenizer, text: str) -> str:
    """Refuse a free text (instruction, reasoning, annotation) holding a special token of
    `tokenizer` such as <|image_pad|>: it would be read as the real marker (a stray image
    placeholder breaks the image-token layout). Returns `text`."""
    found = sorted(t.content for t in tokenizer.added_tokens_decoder.values() if t.special and t.content in text)
    if found:
        shown = text if len(text) <= 80 else text[:77] + "..."
        raise ValueError(f"text {shown!r} contains the special token(s) {found}: instructions, reasoning "
                         f"and annotations must be plain text")
    return text


def encode_prompt(processor: ImageOnlyQwenProcessor, image: np.ndarray | Image.Image, user_text: str) -> PromptInputs:
    """Process one image and the user turn (instruction or stage-1 prompt)."""
    check_free_text(processor.tokenizer, user_text)
    out = processor(images=[check_image(image)], text=[format_user_turn(user_text)], return_tensors="pt")
    return PromptInputs(out["input_ids"][0], out["pixel_values"], out["image_grid_thw"])


def encode_text(processor: ImageOnlyQwenProcessor, text: str) -> list[int]:
    """Token ids of a free text (reasoning, target) without special tokens added."""
    if not text:
        return []
    return processor.tokenizer(check_free_text(processor.tokenizer, text), add_special_tokens=False)["input_ids"]


def collate(
    prompts: list[PromptInputs],
    tails: list[list[int]],
    pad_id: int,
    num_queries: int = 0,
    label_tail: bool = False,
) -> dict[str, torch.Tensor]:
    """Right-padded batch: prefix + tail (+ num_queries slots filled with pad_id).

    Returns input_ids (B, L), attention_mask (B, L), pixel_values (P, 1176),
    image_grid_thw (B, 3), prompt_end (B,) the index of each row's last prompt token, and
    labels (B, L) when label_tail, query_mask (B, L) bool when num_queries > 0.
    """
    if len(prompts) != len(tails) or not prompts:
        raise ValueError(f"need as many tails as prompts (>0), got {len(prompts)} and {len(tails)}")
    seqs = [torch.cat([p.input_ids, torch.tensor(t, dtype=torch.long)]) for p, t in zip(prompts, tails)]
    lengths = [len(s) + num_queries for s in seqs]
    batch, length = len(seqs), max(lengths)
    input_ids = torch.full((batch, length), pad_id, dtype=torch.long)
    attention_mask = torch.zeros(batch, length, dtype=torch.long)
    labels = torch.full((batch, length), IGNORE_INDEX, dtype=torch.long)
    query_mask = torch.zeros(batch, length, dtype=torch.bool)
    for b, (seq, prompt) in enumerate(zip(seqs, prompts)):
        n = len(seq)
        input_ids[b, :n] = seq
        attention_mask[b, : lengths[b]] = 1
        labels[b, len(prompt.input_ids) : n] = seq[len(prompt.input_ids) :]
        query_mask[b, n : n + num_queries] = True
    out = {
        "input_ids": input_ids,
        "attention_mask": attention_mask,
        "pixel_values": torch.cat([p.pixel_values for p in prompts]),
        "image_grid_thw": torch.cat([p.image_grid_thw for p in prompts]),
        "prompt_end": torch.tensor([len(p.input_ids) - 1 for p in prompts], dtype=torch.long),
    }
    if label_tail:
        out["labels"] = labels
    if num_queries:
        out["query_mask"] = query_mask
    return out


def build_lm_batch(
    processor: ImageOnlyQwenProcessor,
    images: list,
    prompts: list[str],
    targets: list[str],
    open_ended: list[bool] | None = None,
) -> dict[str, torch.Tensor]:
    """Stage-1 batch: image + prompt -> target text (+ <|im_end|>, except where `open_ended`:
    the target's first words only), labels on the target only."""
    open_ended = open_ended if open_ended is not None else [False] * len(targets)
    if not len(images) == len(prompts) == len(targets) == len(open_ended):
        raise ValueError("images, prompts, targets and open_ended must have the same length")
    im_end = processor.tokenizer.convert_tokens_to_ids(IM_END)
    encoded = [encode_prompt(processor, im, p) for im, p in zip(images, prompts)]
    tails = [encode_text(processor, t) + ([] if open else [im_end]) for t, open in zip(targets, open_ended)]
    return collate(encoded, tails, _pad_id(processor), label_tail=True)


def build_action_batch(
    processor: ImageOnlyQwenProcessor,
    images: list,
    user_texts: list[str],
    reasonings: list[str] | None,
    num_queries: int,
) -> dict[str, torch.Tensor]:
    """Stage-2 batch: image + user text + reasoning (None/"" for action-only) + query slots."""
    reasonings = reasonings if reasonings is not None else [""] * len(images)
    if not len(images) == len(user_texts) == len(reasonings):
        raise ValueError("images, instructions and reasonings must have the same length")
    encoded = [encode_prompt(processor, im, u) for im, u in zip(images, user_texts)]
    tails = [encode_text(processor, r) for r in reasonings]
    return collate(encoded, tails, _pad_id(processor), num_queries=num_queries)


def _pad_id(processor: ImageOnlyQwenProcessor) -> int:
    return processor.tokenizer.convert_tokens_to_ids(PAD_TOKEN)
