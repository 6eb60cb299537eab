"""Build a tiny random Florence-2 (model + processor) and overfit it to ground one phrase
at one box, so detection can be checked end to end offline. Takes a few seconds."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
from transformers import (CLIPImageProcessorPil, Florence2Config, Florence2ForConditionalGeneration,
                          Florence2Processor, PreTrainedTokenizerFast)

IMAGE_SIDE = 16  # processor input; DaViT stride 4 -> 4x4 tokens + 1 pooled
TARGET_LOCS = (250, 300, 500, 700)  # the box the model learns, in Florence's 0..999 bins


def build_tiny_florence(out: Path, images: list[np.ndarray], phrase: str, steps: int = 150) -> Path:
    special = ["<s>", "<pad>", "</s>", "<unk>", "<image>"]
    tok = Tokenizer(models.BPE(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    tok.train_from_iterator([f"Locate the phrases in the caption: {phrase}"] * 4, trainers.BpeTrainer(
        vocab_size=300, special_tokens=special, initial_alphabet=pre_tokenizers.ByteLevel.alphabet()))
    tokenizer = PreTrainedTokenizerFast(tokenizer_object=tok, bos_token="<s>", eos_token="</s>", pad_token="<pad>",
                                        unk_token="<unk>", extra_special_tokens={"image_token": "<image>"})
    tokenizer.add_tokens([f"<loc_{i}>" for i in range(1000)])
    image_processor = CLIPImageProcessorPil(size={"height": IMAGE_SIDE, "width": IMAGE_SIDE}, do_center_crop=False,
                                            crop_size={"height": IMAGE_SIDE, "width": IMAGE_SIDE})
    image_processor.image_seq_length = (IMAGE_SIDE // 4) ** 2 + 1
    processor = Florence2Processor(image_processor, tokenizer,
                                   post_processor_config={"phrase_grounding": {"banned_grounding_tokens": []}})
    ids = dict(bos_token_id=tokenizer.bos_token_id, eos_token_id=tokenizer.eos_token_id,
               pad_token_id=tokenizer.pad_token_id)
    config = Florence2Config(
        text_config=dict(model_type="bart", vocab_size=len(tokenizer), d_model=32, encoder_layers=1, decoder_layers=1,
                         encoder_attention_heads=2, decoder_attention_heads=2, encoder_ffn_dim=64, decoder_ffn_dim=64,
                         max_position_embeddings=128, decoder_start_token_id=tokenizer.eos_token_id,
                         forced_eos_token_id=tokenizer.eos_token_id, **ids),
        vision_config=dict(depths=[1], patch_size=[7], patch_stride=[4], patch_padding=[3], patch_prenorm=[False],
                           embed_dim=[32], num_heads=[1], num_groups=[1], window_size=4, projection_dim=32,
                           drop_path_rate=0.0),
        image_token_id=tokenizer.image_token_id)
    torch.manual_seed(0)
    model = Florence2ForConditionalGeneration(config)
    inputs = processor(text=[f"<CAPTION_TO_PHRASE_GROUNDING>{phrase}"] * len(images), images=images, return_tensors="pt")
    target = phrase + "".join(f"<loc_{v}>" for v in TARGET_LOCS)
    body = tokenizer(target, add_special_tokens=False).input_ids
    labels = torch.tensor([[tokenizer.bos_token_id, *body, tokenizer.eos_token_id]] * len(images))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    model.train()
    for _ in range(steps):
        loss = model(**inputs, labels=labels).loss
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()
    model.save_pretrained(out)
    processor.save_pretrained(out)
    return out


def expected_box(width: int, height: int) -> np.ndarray:
    """Florence's dequantisation of TARGET_LOCS (bin centre, truncated to int)."""
    x1, y1, x2, y2 = TARGET_LOCS
    return np.array([int((x1 + .5) * width / 1000), int((y1 + .5) * height / 1000),
                     int((x2 + .5) * width / 1000), int((y2 + .5) * height / 1000)], dtype=np.float32)
