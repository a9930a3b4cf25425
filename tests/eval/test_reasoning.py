"""The reasoning stage: the paper's generation prompts, robust extraction, the cache."""

from __future__ import annotations

import json

import pytest

from dnia.eval.gencache import GenerationCache
from dnia.eval.reasoning import (
    EXAMPLE_NO_CUE,
    EXAMPLE_WITH_CUE,
    GENERATION_SHAPES,
    GENERATION_SYSTEM_PROMPT,
    extract_reasoning,
    generate_reasonings,
    generation_prompt,
)
from tests.eval.paper_tex import (
    box_to_text,
    listings_after,
    promptbox_before,
    tcolorbox_after,
)
from tests.eval.tiny_models import CountingGenerator, build_long_tiny

NO_CUE = "subsubsection{Without Affective Cue}"
WITH_CUE = "subsubsection{With Affective Cue}"


@pytest.fixture(scope="module")
def tiny_generator(tmp_path_factory):
    from dnia.eval.scorers import load_generator

    folder = build_long_tiny(tmp_path_factory.mktemp("tiny-long"))
    return load_generator(f"hf:{folder}")


def test_system_prompt_is_the_papers():
    assert (
        promptbox_before("System prompt for generating reasoning and choices.")
        == GENERATION_SYSTEM_PROMPT
    )


def _paper_form(shape: str, goal: str) -> str:
    text = "\n".join(GENERATION_SHAPES[shape]).replace("{destination}", goal)
    return text.replace("{transcription}", "{} # To be filled in").replace(
        "{cues}", "{} # To be filled in"
    )


def test_shapes_are_the_papers():
    no_cue = promptbox_before("Prompt for generating choices and reasoning without affective cue.")
    # The paper's box has a stray "c" after its first slot ("# To be filled in}c").
    assert _paper_form("no-cue", "Cafeteria") == no_cue.replace("filled inc", "filled in")
    with_cue = promptbox_before("Prompt for generating choices and reasoning with affective cue")
    assert _paper_form("cue", "Lab B") == with_cue


@pytest.mark.parametrize(
    ("example", "section"), [(EXAMPLE_NO_CUE, NO_CUE), (EXAMPLE_WITH_CUE, WITH_CUE)]
)
def test_in_context_examples_are_the_papers(example, section):
    box = tcolorbox_after("In-Context Example", section)
    request = box_to_text(box.split("Agent Response")[0])
    (answer,) = listings_after("Agent Response", 1, start_at=section)
    assert example == request + "\n\nAgent Response\n" + answer


def test_generation_prompt_layout():
    prompt = generation_prompt("Go straight and maybe you will see the library.")
    assert prompt.startswith(EXAMPLE_NO_CUE + "\n\nUser Request\n")
    assert prompt.endswith(
        "User Request\n"
        "Task: Find the direction to the library\n"
        "Human Response: Go straight and maybe you will see the library.\n"
        "Question: What are possible next steps? Please always give me 5 possible answers, "
        "starting with A), B), C), D), E).\n\nAgent Response\n"
    )
    block = 'Large pitch change: No Change\nDuration: "Go." => [0.000, 1.000] (1.00 seconds);'
    cued = generation_prompt("Go.", goal="Lab B", cue_block=block)
    assert cued.startswith(EXAMPLE_WITH_CUE)
    assert (
        "Task: Find the direction to Lab B\nHuman Response: Go.\nHuman Vocal Affective Cue:\n"
        + block
        + "\nQuestion:"
        in cued
    )


def test_extraction_of_the_papers_own_answers():
    """The appendix's GPT-4 outputs are not valid JSON (unquoted options, inner quotes)."""
    (no_cue_out,) = listings_after("LLM Output:", 1, start_at=NO_CUE)
    text, source = extract_reasoning(no_cue_out)
    assert source == "field"
    assert text == (
        "The use of 'maybe' indicates uncertainty in the human response, which makes it not "
        "fully trustworthy."
    )
    (cue_out,) = listings_after("LLM Output:", 1, start_at=WITH_CUE)
    text, source = extract_reasoning(cue_out)
    assert source == "field"
    assert text.startswith('The phrase "And then you will probably need to make a left turn" has')
    assert text.endswith("adds to the uncertainty of the direction to make a left turn.")
    # The in-context example (a trailing comma) is read leniently.
    example_json = EXAMPLE_NO_CUE.split("Agent Response\n", 1)[1]
    assert extract_reasoning(example_json)[1] == "json-lenient"


@pytest.mark.parametrize(
    ("output", "expected"),
    [
        (
            '{"Reasoning": "Maybe shows doubt.", "Answer": {"A": "go"}}',
            ("Maybe shows doubt.", "json"),
        ),
        ('Sure! ```json\n{"reasoning": "  Two\\nlines "}\n```', ("Two lines", "json")),
        ("Reasoning: the speaker hesitates.\nA) go\nB) stop", ("the speaker hesitates.", "field")),
        (
            "The speaker sounds unsure of the turn.\nA: Go",
            ("The speaker sounds unsure of the turn.", "text"),
        ),
        ("A: go\nB: stop", ("", "empty")),
        (
            '{\n "Reasoning":"Cut off by the token cap, and the',
            ("Cut off by the token cap, and the", "field"),
        ),
        ("", ("", "empty")),
        ('{"Reasoning": "", "Answer": {}}', ("", "empty")),
    ],
)
def test_extraction_fallbacks(output, expected):
    assert extract_reasoning(output) == expected


def test_generate_with_a_real_model_then_from_the_cache(tiny_generator, tmp_path):
    gen = CountingGenerator(tiny_generator)
    requests = [
        ("LU_001", "Go straight and maybe you will see the library.", None),
        ("LU_002", "Turn left, um, then right.", "Large pitch change: No Change"),
    ]
    first = generate_reasonings(
        requests, gen, cache_dir=tmp_path, max_new_tokens=12, progress=False
    )
    assert gen.prompts == 2
    assert set(first) == {"LU_001", "LU_002"}
    for r in first.values():
        assert r.source in ("json", "json-lenient", "field", "text", "empty")
        assert r.output is not None and r.text == extract_reasoning(r.output)[0]
    again = generate_reasonings(
        requests, gen, cache_dir=tmp_path, max_new_tokens=12, progress=False
    )
    assert gen.prompts == 2  # nothing generated again
    assert again == first
    # Another cue block is another prompt: generated once more, for that clip only.
    changed = [
        requests[0],
        ("LU_002", requests[1][1], "Large pitch change: at time = 5.000 second"),
    ]
    generate_reasonings(changed, gen, cache_dir=tmp_path, max_new_tokens=12, progress=False)
    assert gen.prompts == 3
    files = list(tmp_path.glob("*.jsonl"))
    assert len(files) == 1
    lines = [json.loads(x) for x in files[0].read_text().splitlines()]
    assert len(lines) == 3 and all(x["generator"] == tiny_generator.identity() for x in lines)
    with GenerationCache(tmp_path, tiny_generator.identity(), "test") as cache:
        assert len(cache.rows) == 3
