"""The colour-swap training augmentation: RGB channels permuted, the instruction's colour words to match."""

import torch
from torch import Tensor

CHANNEL_PERMUTATIONS = [(0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]  # all but the identity


class ColourSwap:
    """Training augmentation: permute the RGB channels of every camera and swap the colour words of the
    instruction to match, so an object named by its colour is still the one the words name.

    Without it a small dataset lets the policy recall the target from the scene layout it saw in
    training, since each layout came with one instruction, and ignore the words. ``colour_words``
    names the objects that are pure red, green and blue; the words must be single MiniLM word pieces.
    """

    def __init__(self, colour_words: tuple[str, str, str], probability: float):
        from .text_encoder import load_minilm_tokenizer

        tokenizer = load_minilm_tokenizer()
        ids = [tokenizer.convert_tokens_to_ids(word) for word in colour_words]
        if len(colour_words) != 3 or tokenizer.unk_token_id in ids:
            raise ValueError(f"`colour_words` must be 3 single MiniLM word pieces for R, G, B, got {colour_words}.")
        self.word_ids = torch.tensor(ids)
        self.probability = probability

    def __call__(self, images: list[Tensor], tokens: Tensor) -> tuple[list[Tensor], Tensor]:
        """images: per camera (B, W, 3, H, W); tokens (B, L). One draw per sample, shared by its cameras."""
        batch = tokens.shape[0]
        swapped = torch.rand(batch) < self.probability
        choice = torch.randint(len(CHANNEL_PERMUTATIONS), (batch,))
        perms = torch.tensor([(0, 1, 2)] + CHANNEL_PERMUTATIONS)[torch.where(swapped, choice + 1, 0)]
        # New channel c shows old channel perms[c]: what was pure colour perms[c] now looks like colour c.
        images = [self._permute(x, perms.to(x.device)) for x in images]
        # The word for old colour k becomes the word for the colour c it now shows: perms[c] == k.
        new_colour = torch.argsort(perms, dim=1).to(tokens.device)
        word_ids = self.word_ids.to(tokens.device)
        new_tokens = tokens.clone()
        for colour in range(3):
            new_tokens = torch.where(tokens == word_ids[colour], word_ids[new_colour[:, colour]][:, None], new_tokens)
        return images, new_tokens

    @staticmethod
    def _permute(x: Tensor, perms: Tensor) -> Tensor:
        index = perms.view(perms.shape[0], *([1] * (x.dim() - 4)), 3, 1, 1).expand(*x.shape)
        return torch.gather(x, x.dim() - 3, index)
