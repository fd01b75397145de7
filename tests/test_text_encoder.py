"""Instruction encoders: the hashed default is stable and content-sensitive; UMT5 loads local weights only."""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from methods.pointaction.text_encoder import HashedTextEncoder, UMT5TextEncoder, make_text_encoder, tokenize

ROOT = Path(__file__).resolve().parent.parent


def test_hashed_encoder_shapes_determinism_and_null():
    enc = HashedTextEncoder(dim=32, length=8)
    texts = ["pick up the red cube", "open the drawer", ""]
    out = enc.encode(texts)
    assert out.shape == (3, 8, 32) and out.dtype == torch.float32
    assert torch.equal(out, HashedTextEncoder(dim=32, length=8).encode(texts))
    assert not torch.equal(out[0], out[1])
    assert not torch.equal(out[0], HashedTextEncoder(dim=32, length=8, seed=1).encode(texts[:1])[0])
    # pads, the empty prompt and the null prompt are zeros
    assert out[0, 5:].abs().sum() == 0 and out[0, :5].abs().sum(dim=1).min() > 0
    assert out[2].abs().sum() == 0
    null = enc.null(4)
    assert null.shape == (4, 8, 32) and null.dtype == torch.float32 and null.abs().sum() == 0
    # word order matters (position), and long texts are truncated to `length`
    assert not torch.equal(enc.encode(["cube red"]), enc.encode(["red cube"]))
    assert enc.encode(["a b c d e f g h i j"]).shape == (1, 8, 32)
    with pytest.raises(TypeError):
        enc.encode("one string")


def test_hashed_tokenisation_ignores_case_and_whitespace():
    enc = HashedTextEncoder(dim=16)
    assert tokenize("  Pick UP\tthe  red\ncube. ") == ["pick", "up", "the", "red", "cube"]
    assert torch.equal(enc.encode(["Pick  UP the\tRed cube"]), enc.encode(["pick up the red cube"]))


def test_hashed_encoder_is_stable_across_processes():
    """Another process with another str-hash salt (PYTHONHASHSEED) gives the very same tensor."""
    code = ("import hashlib; from methods.pointaction.text_encoder import HashedTextEncoder as H; "
            "print(hashlib.sha256(H(dim=8).encode(['Stack the green block']).numpy().tobytes()).hexdigest())")
    there = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                           env={**os.environ, "PYTHONHASHSEED": "12345"}).stdout.strip()
    here = hashlib.sha256(HashedTextEncoder(dim=8).encode(["Stack the green block"]).numpy().tobytes()).hexdigest()
    assert there == here


def test_umt5_missing_path_and_unknown_kind(tmp_path):
    missing = tmp_path / "no_such_umt5"
    with pytest.raises(FileNotFoundError, match="no_such_umt5") as err:
        UMT5TextEncoder(str(missing))
    assert "config.json" in str(err.value) and "tokenizer" in str(err.value)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="config.json"):
        make_text_encoder("umt5", 16, path=str(empty))
    with pytest.raises(ValueError, match="path"):
        make_text_encoder("umt5", 16)
    with pytest.raises(ValueError, match="hashed.*umt5"):
        make_text_encoder("clip", 16)
    assert isinstance(make_text_encoder("hashed", 16), HashedTextEncoder)


def test_umt5_encoder_on_a_tiny_local_model(tmp_path):
    """A randomly initialised 1-layer UMT5 and a word-level tokenizer saved to disk: the real load path."""
    from tokenizers import Tokenizer, models, pre_tokenizers, processors
    from transformers import PreTrainedTokenizerFast, UMT5Config, UMT5EncoderModel

    words = ["<pad>", "</s>", "<unk>", "pick", "up", "the", "red", "cube", "open", "drawer"]
    tok = Tokenizer(models.WordLevel({w: i for i, w in enumerate(words)}, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    tok.post_processor = processors.TemplateProcessing(single="$A </s>", special_tokens=[("</s>", 1)])
    PreTrainedTokenizerFast(tokenizer_object=tok, pad_token="<pad>", eos_token="</s>",
                            unk_token="<unk>").save_pretrained(tmp_path / "tokenizer")
    torch.manual_seed(0)
    cfg = UMT5Config(vocab_size=len(words), d_model=16, d_kv=4, d_ff=32, num_layers=1, num_heads=2,
                     pad_token_id=0, eos_token_id=1, decoder_start_token_id=0)
    UMT5EncoderModel(cfg).save_pretrained(tmp_path / "text_encoder")

    enc = make_text_encoder("umt5", 16, path=str(tmp_path), length=8)  # Wan-style folder layout
    assert enc.dim == 16
    out = enc.encode(["pick up the red cube", "open the drawer"])
    assert out.shape == (2, 8, 16) and out.dtype == torch.float32
    assert out[0, :6].abs().sum(dim=1).min() > 0 and out[0, 6:].abs().sum() == 0  # 5 words + </s>, then pads
    assert torch.equal(out, enc.encode(["pick up the red cube", "open the drawer"]))
    assert not torch.equal(out[0], out[1])
    assert enc.null(3).shape == (3, 8, 16)
    with pytest.raises(ValueError, match="text_dim=32"):
        make_text_encoder("umt5", 32, path=str(tmp_path), length=8)
