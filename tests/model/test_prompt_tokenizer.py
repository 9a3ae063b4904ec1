import torch

from selvla.model.prompt_tokenizer import BOS_ID, PAD_ID, HashedWordTokenizer, PromptEmbedding


def test_ids_are_stable_case_insensitive_and_padded():
    tok = HashedWordTokenizer(vocab_size=100, max_tokens=8)
    ids, mask = tok(["Sort the batteries.", "sort THE batteries ."])
    assert ids.shape == (2, 8) and ids.dtype == torch.long
    assert torch.equal(ids[0], ids[1])
    assert ids[0, 0] == BOS_ID and mask[0].sum() == 5  # BOS + 3 words + "."
    assert (ids[0, 5:] == PAD_ID).all() and not mask[0, 5:].any()
    assert ((ids[0, 1:5] >= 2) & (ids[0, 1:5] < 100)).all()


def test_unseen_words_empty_prompts_and_long_prompts_work():
    tok = HashedWordTokenizer(vocab_size=50, max_tokens=4)
    _, mask = tok(["xylophonic zebrafication", "", "a b c d e f g"])
    assert mask[0].sum() == 3
    assert mask[1].tolist() == [True, False, False, False]  # BOS only
    assert mask[2].all()  # truncated to max_tokens


def test_embedding_shape():
    tok = HashedWordTokenizer(vocab_size=50, max_tokens=6)
    ids, _ = tok(["turn the valve"])
    assert PromptEmbedding(50, 6, 16)(ids).shape == (1, 6, 16)
