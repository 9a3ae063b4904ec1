import json

import pytest

from selvla.labeling.schema import (
    MAX_SUMMARY_CHARS,
    REASONING_KEYS,
    AnswerError,
    answer_schema,
    parse_answer,
)

GOOD = {
    "movement": "down",
    "gripper": "closing",
    "visual_cues": "cube under the gripper",
    "sequence_check": "after approaching comes grasping",
    "phase": "grasping",
    "cameras": {"external": False, "thermal": False, "tactile": True},
    "summary": "The gripper closes on the cube.",
}


def test_schema_enumerates_phases_and_requires_boolean_cameras(toy_workflow):
    schema = answer_schema(toy_workflow)
    assert schema["properties"]["phase"]["enum"] == list(toy_workflow.distinct_phases)
    cameras = schema["properties"]["cameras"]
    assert cameras["required"] == ["external", "thermal", "tactile"]
    assert all(p == {"type": "boolean"} for p in cameras["properties"].values())
    assert schema["required"][:4] == list(REASONING_KEYS)  # reasoning before the decision
    assert schema["additionalProperties"] is False


def test_clean_answer(toy_workflow):
    answer = parse_answer(json.dumps(GOOD), toy_workflow)
    assert answer.phase == "grasping"
    assert answer.cameras == {"external": False, "thermal": False, "tactile": True}
    assert answer.reasoning["movement"] == "down"
    assert parse_answer(json.dumps(answer.to_json()), toy_workflow) == answer


@pytest.mark.parametrize(
    "text",
    [
        "```json\n" + json.dumps(GOOD) + "\n```",
        "Here is my analysis.\n```\n" + json.dumps(GOOD, indent=2) + "\n```\nDone.",
        "<think>phase could be {approaching}?</think>" + json.dumps(GOOD),
        "Sure! " + json.dumps(GOOD) + " Hope this helps {:)",
    ],
)
def test_fenced_and_wrapped_answers(text, toy_workflow):
    assert parse_answer(text, toy_workflow).phase == "grasping"


def test_lenient_forms_with_one_meaning(toy_workflow):
    loose = {
        **GOOD,
        "phase": " Grasping ",
        "cameras": {"External": 0, "thermal": "false", "tactile": 1},
    }
    answer = parse_answer(json.dumps(loose), toy_workflow)
    assert answer.phase == "grasping" and answer.cameras["tactile"] is True
    listed = {**GOOD, "cameras": ["external", "thermal"]}
    assert parse_answer(json.dumps(listed), toy_workflow).cameras == {
        "external": True,
        "thermal": True,
        "tactile": False,
    }
    del loose["movement"]  # reasoning is asked for, not required
    assert "movement" not in parse_answer(json.dumps(loose), toy_workflow).reasoning


def test_over_long_summary_is_cut_to_one_line(toy_workflow):
    long = {**GOOD, "summary": "line one\nline two " + "x" * 1000}
    summary = parse_answer(json.dumps(long), toy_workflow).summary
    assert "\n" not in summary and len(summary) == MAX_SUMMARY_CHARS and summary.endswith("…")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "empty answer"),
        ("I think it is grasping.", "no JSON object"),
        ('{"phase": "grasping", "cameras": {"external": tru', "truncated JSON"),
        (
            '{"phase": "grasping", "cameras": {"external": 1, "thermal": 0, "tactile": 1}}',
            "lacks 'summary'",
        ),
        (
            json.dumps({**GOOD, "phase": "rotating"}),
            "phase 'rotating' is not in workflow 'toy_pick'",
        ),
        (json.dumps({**GOOD, "phase": 3}), "phase must be a string"),
        (
            json.dumps({**GOOD, "cameras": {"external": True, "thermal": False}}),
            "lacks \\['tactile'\\]",
        ),
        (
            json.dumps({**GOOD, "cameras": {**GOOD["cameras"], "lidar": True}}),
            "unknown cameras \\['lidar'\\]",
        ),
        (
            json.dumps({**GOOD, "cameras": {**GOOD["cameras"], "tactile": "maybe"}}),
            "must be true or false",
        ),
        (json.dumps({**GOOD, "cameras": "tactile"}), "cameras must be an object"),
        ("[1, 2, 3]", "no JSON object"),
    ],
)
def test_malformed_answers_say_why(text, message, toy_workflow):
    with pytest.raises(AnswerError, match=message):
        parse_answer(text, toy_workflow)


def test_over_long_answer_is_rejected(toy_workflow):
    text = "reasoning " * 3000 + json.dumps(GOOD)
    with pytest.raises(AnswerError, match="over the limit"):
        parse_answer(text, toy_workflow)
    assert parse_answer(text, toy_workflow, max_chars=10**6).phase == "grasping"


def test_per_image_phases_schema_and_parsing(toy_workflow):
    schema = answer_schema(toy_workflow, images=3)
    listed = schema["properties"]["image_phases"]
    assert listed["minItems"] == listed["maxItems"] == 3
    assert listed["items"]["enum"] == list(toy_workflow.distinct_phases)
    assert schema["required"].index("image_phases") < schema["required"].index("phase")
    answer = {**GOOD, "image_phases": ["approaching", "Grasping", "grasping"]}
    parsed = parse_answer(json.dumps(answer), toy_workflow, images=3)
    assert parsed.image_phases == ("approaching", "grasping", "grasping")
    assert parse_answer(json.dumps(parsed.to_json()), toy_workflow, images=3) == parsed
    with pytest.raises(AnswerError, match="image_phases has 2 entries, expected 3"):
        parse_answer(
            json.dumps({**answer, "image_phases": ["grasping"] * 2}), toy_workflow, images=3
        )
    with pytest.raises(AnswerError, match=r"image_phases\[1\] 'rotating' is not in workflow"):
        bad = {**answer, "image_phases": ["grasping", "rotating", "grasping"]}
        parse_answer(json.dumps(bad), toy_workflow, images=3)
    with pytest.raises(AnswerError, match="lacks 'image_phases'"):
        parse_answer(json.dumps(GOOD), toy_workflow, images=3)
