import numpy as np
import pytest
from transformers import AutoProcessor, AutoTokenizer

from intentionvla.model import train_tokenizer
from intentionvla.model.processor import ImageOnlyQwenProcessor, build_image_processor, format_user_turn
from intentionvla.model.tokenizer import IM_END, IMAGE_PAD, SPECIAL_TOKENS

TEXTS = ["move left to phone", "move forward right to marker", "give me the phone"] * 5


def test_tokenizer_has_qwen_special_tokens_and_round_trips(tmp_path):
    tok = train_tokenizer(TEXTS, vocab_size=400)
    ids = tok.convert_tokens_to_ids(list(SPECIAL_TOKENS))
    assert len(set(ids)) == len(SPECIAL_TOKENS) and tok.unk_token_id not in ids
    assert tok.eos_token == IM_END and tok.pad_token == "<|endoftext|>"
    text = f"<|im_start|>user\nmove left to the unseen object ✓{IM_END}"
    enc = tok(text, add_special_tokens=False)["input_ids"]
    assert tok.decode(enc) == text  # byte-level: any text survives
    assert enc[-1] == tok.eos_token_id
    tok.save_pretrained(tmp_path)
    again = AutoTokenizer.from_pretrained(tmp_path)
    assert again(text, add_special_tokens=False)["input_ids"] == enc


def test_tokenizer_rejects_bad_arguments():
    with pytest.raises(ValueError, match="vocab_size"):
        train_tokenizer(TEXTS, vocab_size=10)
    with pytest.raises(ValueError, match="non-empty"):
        train_tokenizer(["", ""])


def test_image_only_processor_expands_image_tokens_and_reloads(tmp_path):
    tok = train_tokenizer(TEXTS, vocab_size=400)
    proc = ImageOnlyQwenProcessor(build_image_processor(56 * 56, 168 * 168), tok)
    image = np.zeros((224, 224, 3), np.uint8)
    out = proc(images=[image], text=[format_user_turn("give me the phone")], return_tensors="pt")
    assert out["image_grid_thw"].tolist() == [[1, 12, 12]]  # 168 px / 14 = 12 patches a side
    assert int((out["input_ids"] == tok.convert_tokens_to_ids(IMAGE_PAD)).sum()) == 36  # 12*12 / 2^2
    assert out["pixel_values"].shape == (144, 3 * 2 * 14 * 14)
    proc.save_pretrained(tmp_path)
    again = AutoProcessor.from_pretrained(tmp_path)  # registered: no torchvision needed
    assert isinstance(again, ImageOnlyQwenProcessor)
    out = again(images=[image], text=[format_user_turn("x")], return_tensors="pt")
    assert out["image_grid_thw"].tolist() == [[1, 12, 12]]


def test_image_processor_bounds_are_checked():
    with pytest.raises(ValueError, match="min_pixels"):
        build_image_processor(200 * 200, 100 * 100)
