"""How many examples a property test tries: its count under the `ci` Hypothesis profile, in proportion
under the others (the profiles are registered in tests/conftest.py).

    @examples(300)            # 300 under `ci`, 50 under `dev`, 3,000 under `thorough`
    @given(formulas(), SIGNALS)
    def test_negation_flips_the_sign(formula, signal): ...
"""

from hypothesis import settings

CI_EXAMPLES = 300  # the `ci` profile's count: a property whose check is cheap tries this many


def examples(ci_count: int) -> settings:
    """Settings of the loaded profile with `ci_count` examples scaled to it (a property compared with a slow
    reference, a naive O(n^3) until say, names fewer)."""
    loaded = settings()
    return settings(loaded, max_examples=max(10, round(ci_count * loaded.max_examples / CI_EXAMPLES)))
