"""The prompt texts in `prompts/`, read once each: every LLM stage takes its templates from here."""

from functools import lru_cache
from string import Template

from app.core.paths import PROMPTS_DIR


@lru_cache(maxsize=None)
def prompt_template(name: str) -> Template:
    """`prompts/<name>.txt` with its `$placeholders`."""
    return Template((PROMPTS_DIR / f"{name}.txt").read_text())


def prompt_text(name: str) -> str:
    """`prompts/<name>.txt` as it stands (a system prompt, a primer)."""
    return prompt_template(name).template.strip()
