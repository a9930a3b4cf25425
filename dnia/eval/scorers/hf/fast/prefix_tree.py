"""A prefix tree over the token ids of the prompts of one scoring call.

The prompts of a grid run share long runs of tokens: every prompt starts
with the system prompt, every prompt of a clip with its transcription, the
cue modes of a clip with its cue block.  :func:`build_tree` arranges the
prompts (as token id sequences) so that each run shared by several of them
is computed once: a :class:`Node` covers the first ``depth`` tokens its
items share; its ``children`` extend it by a further shared run, its
``leaves`` are the items scored from it directly (their remaining tokens
batched).  A branch is kept only where it saves at least ``min_saving``
token computations (a forward pass has a fixed cost too); where the run a
group shares is shorter than that, the group is split where its items part
and each part branched on its own (so two clips whose transcriptions start
with the same word still each get their transcription computed once).

Pure Python: no model, no torch (:class:`dnia.eval.scorers.hf.scorer.HfScorer`
runs the tree).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

#: Token computations a branch must save to get passes of its own.
MIN_SAVING = 32


@dataclass
class Node:
    """A shared run of tokens and what is scored after it.

    Attributes
    ----------
    depth:
        How many leading tokens every item below the node shares (the node's
        key/value cache covers them).
    first:
        An item below the node (its first ``depth`` tokens are the node's).
    leaves:
        Items scored from the node's cache: each keeps at least one token
        after ``depth``, whose logits are its output.
    children:
        Nodes that extend this one by a run of tokens shared by their items.
    """

    depth: int
    first: int
    leaves: list[int] = field(default_factory=list)
    children: list[Node] = field(default_factory=list)

    def walk(self) -> Iterator[Node]:
        """This node and every node below it, parents first."""
        yield self
        for child in self.children:
            yield from child.walk()

    def items(self) -> list[int]:
        """Every item below the node."""
        return [i for node in self.walk() for i in node.leaves]


def common_prefix(seqs: Sequence[Sequence[int]], start: int = 0) -> int:
    """The length of the prefix every one of ``seqs`` shares (they share ``start`` already)."""
    n = min(len(s) for s in seqs)
    first = seqs[0]
    for s in seqs[1:]:
        i = start
        while i < n and s[i] == first[i]:
            i += 1
        n = i
        if n == start:
            break
    return n


def build_tree(
    seqs: Sequence[Sequence[int]],
    indices: Sequence[int] | None = None,
    depth: int = 0,
    min_saving: int = MIN_SAVING,
) -> Node:
    """The prefix tree of ``seqs[i]`` for ``i`` in ``indices`` (default all), below ``depth``.

    Every item keeps at least one token after the depth of the node it is a
    leaf of.  Items with the same token ids are leaves of the same node, side
    by side.

    Raises
    ------
    ValueError
        For an empty sequence, or one not longer than ``depth``.
    """
    chosen = list(range(len(seqs))) if indices is None else list(indices)
    if not chosen:
        raise ValueError("no sequences")
    if any(len(seqs[i]) <= depth for i in chosen):
        raise ValueError(f"every sequence needs a token after the first {depth}")
    node = Node(depth, chosen[0])
    by_next: dict[int, list[int]] = {}
    for i in chosen:
        by_next.setdefault(seqs[i][depth], []).append(i)
    for group in by_next.values():
        _branch(seqs, group, node, min_saving)
    return node


def _branch(seqs: Sequence[Sequence[int]], group: list[int], node: Node, min_saving: int) -> None:
    """Put ``group`` (items of ``node`` whose next tokens agree) below ``node``: one child
    where the run they share saves ``min_saving``, else split where they part.

    A short shared run (the same first word of two clips' transcriptions,
    say) is not worth a pass of its own, but the items after it may still
    share long runs in smaller groups (each clip's transcription, read by
    all its modes or rotations): each such group is branched on its own,
    from ``node``, so only the short run is computed more than once.
    """
    depth = node.depth
    if len(group) == 1:
        node.leaves += group
        return
    # Keep at least one token per item after the shared run: its logits are the output.
    parted = common_prefix([seqs[i] for i in group], depth)
    shared = min(parted, *(len(seqs[i]) - 1 for i in group))
    if shared > depth and (shared - depth) * (len(group) - 1) >= min_saving:
        node.children.append(build_tree(seqs, group, shared, min_saving))
        return
    parts: dict[int, list[int]] = {}
    if parted < min(len(seqs[i]) for i in group):  # they part at ``parted``: split there
        for i in group:
            parts.setdefault(seqs[i][parted], []).append(i)
    if len(parts) < 2:
        node.leaves += group
        return
    for part in parts.values():
        _branch(seqs, part, node, min_saving)


def computed_tokens(tree: Node, seqs: Sequence[Sequence[int]]) -> int:
    """Tokens a run of ``tree`` computes: each node's run once, each leaf's rest once."""
    total = 0
    for node in tree.walk():
        total += sum(len(seqs[i]) - node.depth for i in node.leaves)
        total += sum(child.depth - node.depth for child in node.children)
    return total
