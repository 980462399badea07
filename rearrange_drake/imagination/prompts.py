"""Prompt generation (paper Sect. III-E.1): class names and counts filled into sentences.

Works for any class name and any count (the authors' code broke above ten of a class).
"""

import dataclasses as dc
import functools
from collections import Counter
from pathlib import Path

import yaml

DEFAULT_DATABASE = Path(__file__).resolve().parent / "data" / "prompts.yaml"


class PromptError(ValueError):
    pass


@dc.dataclass(frozen=True)
class PromptDatabase:
    templates: tuple[str, ...]
    adjectives: tuple[str, ...]
    style: str
    negative: str
    number_words: tuple[str, ...]
    singular: dict
    plural: dict


@functools.cache
def load_database(path: str | None = None) -> PromptDatabase:
    path = Path(path or DEFAULT_DATABASE)
    try:
        raw = yaml.safe_load(path.read_text())
    except OSError as e:
        raise PromptError(f"{path}: cannot read: {e.strerror}") from None
    except yaml.YAMLError:
        raise PromptError(f"{path}: not valid YAML") from None
    required = ("templates", "adjectives", "style", "negative", "number_words")
    for key in required:
        if not isinstance(raw, dict) or key not in raw:
            raise PromptError(f"{path}: {key}: missing")
    for k, t in enumerate(raw["templates"]):
        if "{objects}" not in t:
            raise PromptError(f"{path}: templates[{k}]: needs an {{objects}} gap")
    return PromptDatabase(tuple(raw["templates"]), tuple(raw["adjectives"]) or ("",),
                          str(raw["style"]), " ".join(str(raw["negative"]).split()),
                          tuple(raw["number_words"]), dict(raw.get("singular") or {}),
                          dict(raw.get("plural") or {}))


def count_word(n: int, db: PromptDatabase) -> str:
    return db.number_words[n] if 0 <= n < len(db.number_words) else str(n)


def noun(name: str, n: int, db: PromptDatabase) -> str:
    if n == 1:
        return db.singular.get(name, name)
    if name in db.plural:
        return db.plural[name]
    last = name.split()[-1]
    head = name[: len(name) - len(last)]
    if last.endswith(("s", "x", "z", "ch", "sh")):
        return head + last + "es"
    if last.endswith("y") and last[-2:-1] not in "aeiou":
        return head + last[:-1] + "ies"
    return head + last + "s"


def describe_objects(labels, db: PromptDatabase) -> str:
    """'one fork, two knives and one spoon' (classes in order of first appearance)."""
    counts = Counter(labels)
    if not counts:
        raise PromptError("no objects to describe")
    parts = [f"{count_word(n, db)} {noun(name, n, db)}" for name, n in counts.items()]
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def make_prompts(labels, db: PromptDatabase | None = None) -> list[str]:
    """Every template with every adjective: several prompts per scene."""
    db = db or load_database()
    objects = describe_objects(labels, db)
    prompts = []
    for template in db.templates:
        for adjective in db.adjectives:
            text = template.format(objects=objects, adjective=adjective, style=db.style)
            prompts.append(text[0].upper() + text[1:])
    return prompts


def negative_prompt(db: PromptDatabase | None = None) -> str:
    return (db or load_database()).negative
