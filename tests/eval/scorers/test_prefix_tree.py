"""The prefix tree of the hf: scorer: its shape, and the same log-probabilities as scoring
each prompt alone on the paper's whole grid of prompts (tiny GPT-2 and SmolLM2)."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from dnia.eval import attack
from dnia.eval.run.runner import grid_modes, run_eval
from dnia.eval.scorers.hf.fast.prefix_tree import build_tree, computed_tokens
from dnia.paths import sample_root
from dnia.prompting.cue_texts import CueTexts
from dnia.prompting.prompts import build_prompts
from dnia.root import open_root


def random_family(seed: int, n: int = 40) -> list[list[int]]:
    """Sequences that share runs the way grid prompts do: a common head, then branches."""
    rng = random.Random(seed)
    head = [rng.randrange(50) for _ in range(30)]
    branches = [[rng.randrange(50) for _ in range(rng.randrange(1, 40))] for _ in range(5)]
    out = []
    for _ in range(n):
        seq = list(head)
        for _ in range(rng.randrange(1, 4)):
            seq += rng.choice(branches)
        seq += [rng.randrange(50) for _ in range(rng.randrange(1, 6))]
        out.append(seq)
    out.append(list(out[0]))  # a duplicate
    out.append(head[:5])  # a short one
    return out


@pytest.mark.parametrize("seed", range(5))
def test_every_item_is_one_leaf_with_a_token_after_its_node(seed: int) -> None:
    seqs = random_family(seed)
    tree = build_tree(seqs)
    leaves = sorted(tree.items())
    assert leaves == list(range(len(seqs)))
    for node in tree.walk():
        for i in node.leaves:
            assert len(seqs[i]) > node.depth
            assert seqs[i][: node.depth] == seqs[node.first][: node.depth]
        for child in node.children:
            assert child.depth > node.depth
            assert all(
                seqs[i][: child.depth] == seqs[child.first][: child.depth] for i in child.items()
            )
    total = sum(map(len, seqs))
    assert computed_tokens(tree, seqs) < total
    # Without a branch worth its pass, everything is a leaf of the root.
    flat = build_tree(seqs, min_saving=10**9)
    assert flat.children == [] and computed_tokens(flat, seqs) == total


def test_a_branch_needs_a_token_left_for_each_item() -> None:
    tree = build_tree([[1, 2, 3], [1, 2, 3], [1, 2, 3, 4]], min_saving=1)
    (child,) = tree.children
    assert child.depth == 2 and sorted(child.items()) == [0, 1, 2]
    with pytest.raises(ValueError, match="needs a token"):
        build_tree([[1], []])


@pytest.mark.parametrize("start", [1, 3])
def test_groups_that_start_alike_still_share_their_own_runs(start: int) -> None:
    """Two clips whose runs after the head begin with the same ``start`` tokens (the same
    first word) and a third that does not: too short a run for a pass, but each clip's long
    run is still its own branch, computed once, not once per mode."""
    head, word = list(range(100, 120)), list(range(200, 200 + start))
    runs = [word + [c * 1000 + k for k in range(40)] for c in (1, 2)] + [list(range(3000, 3040))]
    seqs = [head + run + [5000 + c * 10 + m, 9] for c, run in enumerate(runs) for m in range(3)]
    tree = build_tree(seqs)
    (system,) = tree.children
    assert system.depth == len(head) and system.leaves == []
    assert sorted(sorted(c.items()) for c in system.children) == [[0, 1, 2], [3, 4, 5], [6, 7, 8]]
    assert sorted(c.depth for c in system.children) == [60] + [60 + start] * 2
    # the head once, each clip's run once (the shared first word once per clip), 2 per item
    assert computed_tokens(tree, seqs) == len(head) + 2 * start + 3 * 40 + 9 * 2


def grid_items(records, root):
    """The paper's grid of prompts for ``records`` (reasonings written here, per mode)."""
    modes = grid_modes()
    cues = CueTexts.load(root, records, modes)
    items = []
    for m in modes:
        texts = cues.of(m)
        paraphrases = (
            attack.rule_attack(attack.attack_requests(records, texts)) if m.attack else None
        )
        reasonings = (
            {
                r.clip_id: f"In {r.clip_id} the speaker {'hesitates' if 'LU' in r.clip_id else 'rises in pitch'} "
                f"before the last turn, so the instruction may not be trustworthy ({m.name})."
                for r in records
            }
            if m.reasoning
            else None
        )
        items += build_prompts(
            records, [m], cue_texts=texts, reasonings=reasonings, attack=paraphrases
        )
    return items


def plain_scores(scorer, items):
    import torch

    with torch.inference_mode():
        return [
            torch.log_softmax(scorer._plain_logits(scorer.encode(i.prompt)), -1)[
                scorer.letter_ids
            ].tolist()
            for i in items
        ]


def pick(lp):
    return max(range(5), key=lambda k: lp[k])


def assert_same(tree, plain, tol=1e-4):
    worst = max(abs(a - b) for x, y in zip(tree, plain) for a, b in zip(x, y))
    assert worst <= tol, worst
    assert [pick(x) for x in tree] == [pick(y) for y in plain]


@pytest.mark.slow
@pytest.mark.parametrize("batch_size", [1, 3, 8])
def test_the_grid_on_the_tree_equals_each_prompt_alone_tiny(
    tiny_lm_folder: Path, batch_size: int
) -> None:
    from dnia.eval.scorers import load_scorer

    root = open_root(sample_root())
    items = grid_items(root.records(), root)
    assert len(items) == 22 * 10
    scorer = load_scorer(f"hf:{tiny_lm_folder}", batch_size=batch_size, verify=False)
    tree = scorer.score(items)
    enc = [scorer.encode(i.prompt) for i in items]
    assert computed_tokens(build_tree(enc), enc) < 0.8 * sum(map(len, enc))
    assert_same(tree, plain_scores(scorer, items))


@pytest.mark.slow
def test_the_grid_on_the_tree_equals_each_prompt_alone_smollm2(
    smollm2_folder: Path, one_torch_thread
) -> None:
    """SmolLM2-135M in float32 on every grid prompt of two clips (44 prompts).

    About 2 minutes on a 2-core CPU, most of it the 44 prompts scored one at a time as
    the reference: the exactness of the tree on a real model's grid (within 1e-4) is
    what the speed of ``hf:`` rests on, and it needs the full grid of a clip with cues."""
    from dnia.eval.scorers import load_scorer

    root = open_root(sample_root())
    records = [r for r in root.records() if r.clip_id in ("LU_002", "VU_004")]
    items = grid_items(records, root)
    scorer = load_scorer(f"hf:{smollm2_folder}", batch_size=8, verify=False)
    assert_same(scorer.score(items), plain_scores(scorer, items))


def test_a_grid_run_gives_each_scorer_call_whole_clips(
    tiny_lm_folder: Path, tmp_path: Path
) -> None:
    """``run_eval`` scores every mode of a clip in one call (so the tree sees them together)."""
    from dnia.eval.scorers import load_scorer

    inner = load_scorer(f"hf:{tiny_lm_folder}", batch_size=4)
    calls: list[list] = []

    class Recording:
        spec = inner.spec

        def identity(self):
            return inner.identity()

        def score(self, items):
            calls.append(list(items))
            return inner.score(items)

    modes = "transcript,cues-noreason,cues-noreason[pitch],transcript+attack=rule"
    outcome = run_eval(sample_root(), Recording(), modes, out=tmp_path / "o", chunk_size=8)
    assert outcome.scored == 40 and [m.scored for m in outcome.modes] == [10, 10, 10, 10]
    for call in calls:
        clips = {i.clip_id for i in call}
        assert len(call) == 4 * len(clips)  # every mode of each of its clips
        assert len(call) >= 8 or call is calls[-1]
    again = run_eval(sample_root(), Recording(), modes, out=tmp_path / "o", chunk_size=8)
    assert again.scored == 0
