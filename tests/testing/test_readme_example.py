"""My scheduler keeps my model safe: property-based tests with twinguard.testing (start here)."""

from hypothesis import given, settings

from twinguard.testing import assert_safety_at_least, assert_safety_over_box, points, reference_model

MODEL = reference_model("""mdp
const double q;  // the chance that a leg damages the wing (unknown: the tests range over it)
module corridor
  x : [0..4] init 0;  // position: 4 is the delivery
  d : [0..2] init 0;  // damage: 2 is a wing failure
  [slow] x<4 & d<2 -> q/4:(d'=d+1) + 1-q/4:(x'=x+1);
  [fast] x<3 & d<2 -> q:(d'=d+1) + 1-q:(x'=x+2);
  [stop] x=4 | d=2 -> true;
endmodule
rewards "cost" [slow] true : 3; [fast] true : 1; endrewards
label "goal" = x=4;
label "crash" = d=2;
""")  # built once; a path to a .prism file, or a scenario, works the same


def cautious(state: dict[str, int]) -> str:
    """My scheduler: fast while the wing is intact and two cells remain, else slow."""
    return "fast" if state["d"] == 0 and state["x"] < 3 else "slow"


@settings(max_examples=20, deadline=None)
@given(q=points({"q": (0.001, 0.2)}))
def test_cautious_is_safe_at_every_q_drawn(q):
    assert_safety_at_least(MODEL, cautious, 0.9, params=q)  # solved exactly, without Storm


def test_cautious_is_safe_over_the_whole_box():
    assert_safety_over_box(MODEL, cautious, 0.9, "0.001<=q<=0.2")  # certified for every q in it
