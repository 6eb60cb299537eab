"""Shared pieces of the model / inference tests: the tokenizer corpus of tiny random
policies and a short overfitting loop (so a test can teach a tiny VLM one reasoning)."""
import torch

TEXTS = ["move left to phone", "move forward right to marker", "give me the phone",
         "the user wants the phone, so grasp it and hand it over"] * 5


def overfit_lm(policy, batch: dict, steps: int, lr: float = 3e-3) -> float:
    """Full-batch AdamW on the backbone's LM loss; returns the last loss."""
    opt = torch.optim.AdamW(policy.backbone.parameters(), lr=lr)
    policy.train()
    for _ in range(steps):
        loss = policy.lm_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    policy.eval()
    return loss.item()


def tiny_composite_backbone():
    """A BackboneConfig for a random composite backbone (no wheel): 64 px images, 2 x 2
    image tokens, a 2-layer Llama of width 64."""
    from intentionvla.model import BackboneConfig, SmallBackboneSpec

    return BackboneConfig(preset="small", small=SmallBackboneSpec(pretrained=False, image_size=64, image_grid=2))


def build_tiny_sentence_encoder(out, texts: list[str], width: int = 16):
    """A random BERT (width `width`, one layer) + a word-level tokenizer over `texts`, saved
    at `out` the way a sentence-transformers folder is (model.object_poses.text_encoder reads it)."""
    from tokenizers import Tokenizer, models, normalizers, pre_tokenizers
    from transformers import BertConfig, BertModel, PreTrainedTokenizerFast

    words = sorted({w for t in texts for w in t.lower().replace(".", " ").replace(",", " ").split()})
    vocab = {w: i for i, w in enumerate(["[PAD]", "[UNK]", "[CLS]", "[SEP]", *words])}
    tok = Tokenizer(models.WordLevel(vocab, unk_token="[UNK]"))
    tok.normalizer = normalizers.Lowercase()
    tok.pre_tokenizer = pre_tokenizers.Sequence([pre_tokenizers.Whitespace()])
    tokenizer = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="[UNK]", pad_token="[PAD]",
                                        cls_token="[CLS]", sep_token="[SEP]")
    torch.manual_seed(0)
    model = BertModel(BertConfig(vocab_size=len(vocab), hidden_size=width, num_hidden_layers=1, num_attention_heads=2,
                                 intermediate_size=2 * width, max_position_embeddings=64))
    model.save_pretrained(out)
    tokenizer.save_pretrained(out)
    return out
