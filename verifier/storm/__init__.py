"""twinguard.verifier.storm: the one layer that talks to Storm (through stormpy). Nothing outside this
package imports stormpy; everything else calls the functions below and holds Storm's models,
properties and schedulers as opaque handles.

* programs -- :func:`parse_program`, :func:`define_constants`, :func:`parse_property`,
  :func:`parse_properties` (formulas, or files of them), :func:`program_variables`, :func:`describe` (inspect);
* models -- :func:`build` (once: a parametric MDP, or a plain one) returning a :class:`BuiltModel`
  that instantiates a valuation without re-parsing; :func:`with_initial_state`,
  :func:`initial_state` (the only one; a model with several is refused), :func:`initial_states`;
* checking -- :func:`sound_environment`, :func:`value` (sound bounds at the initial state, widened by
  the floating-point error), :func:`value_vectors` (at every state), :func:`holds` (qualitative),
  :func:`scheduler`, :func:`induced`, :func:`scheduler_choice(s) <scheduler_choices>`; the user's properties:
  :func:`prepare_property`, :func:`check_user_property`;
* transition functions -- :meth:`BuiltModel.functions` (every entry's exact polynomial,
  :class:`EntryFunctions`), :func:`origin` (the command and updates behind an entry);
* arrays -- :func:`export_arrays` (:class:`ModelArrays`), :func:`check_stochastic`,
  :func:`dtmc_from_matrix`, :func:`restrict_to_reachable`, :func:`state_values`,
  :func:`boolean_variables`;
* exact arithmetic -- :func:`build_exact` (the MDP in rationals), :func:`exact_value` and
  :func:`exact_chain` (Storm's exact engine), :func:`exact_text`, :func:`same_states`;
* explanations -- :func:`model_of` (a DTMC or MDP from arrays: a policy's chain, a witness's
  sub-model), :func:`most_probable_paths` (Storm's k most probable paths into a set of states);
* multi-objective -- :class:`WeightedSum`, :func:`multi_value`;
* regions -- :func:`region`, :func:`parametric_chain` (a scheduler on the parametric MDP),
  :func:`extremum` (parameter lifting, certified: :class:`Extremum`); interval MDPs built from
  arrays (:func:`interval_mdp`) checked with robust resolution (:func:`robust_check`);
* export -- :func:`drn_text`, :func:`dot_text`, :func:`explicit_texts` (PRISM's explicit files),
  :func:`load_drn` (a DRN file read back);
* isolation and logs -- :func:`call` (Storm errors as twinguard errors, Storm's log off stdout),
  :func:`storm_log`, :func:`run_isolated` (a child process under time and memory limits),
  :func:`run_with_timeout`; :class:`Helpers` (forked processes computing ahead of the parent,
  :func:`can_fork_helpers`); :func:`versions`;
* the handles' names in signatures -- :data:`Program`, :data:`Model`, :data:`Property`, ... (``Any``
  to the type checker: stormpy ships no types).
"""

from ._arrays import (
    ModelArrays,
    boolean_variables,
    check_stochastic,
    dtmc_from_matrix,
    export_arrays,
    restrict_to_reachable,
    state_values,
)
from ._calls import call, storm_log, versions
from ._check import (
    UserProperty,
    check_user_property,
    holds,
    induced,
    initial_state,
    initial_states,
    only_these_states,
    prepare_property,
    rounding,
    scheduler,
    scheduler_choice,
    scheduler_choices,
    sound_environment,
    value,
    value_vectors,
    widened,
)
from ._exact import ExactValue, build_exact, exact_chain, exact_text, exact_value, fraction_text, same_states
from ._explain import model_of, most_probable_paths
from ._export import FORMATS as EXPORT_FORMATS
from ._export import dot_text, drn_text, explicit_texts, load_drn
from ._functions import EntryFunctions, origin
from ._handles import Environment, Formula, Hint, Model, Program, Property, Region, Scheduler, Variable
from ._interval import interval_mdp, robust_check
from ._isolate import run_isolated, run_with_timeout
from ._lifting import Extremum, engine_for, engine_name, extremum, parametric_chain, prove, region, set_choices
from ._model import BuiltModel, build, check_structure_defined, with_initial_state
from ._multi import WeightedSum, multi_value
from ._program import (
    define_constants,
    describe,
    has_labels_and_reward,
    parameter_names,
    parse_program,
    parse_properties,
    parse_property,
    program_variables,
)

__all__ = [
    "parse_program",
    "define_constants",
    "parse_property",
    "parse_properties",
    "parameter_names",
    "program_variables",
    "has_labels_and_reward",
    "describe",
    "BuiltModel",
    "EntryFunctions",
    "origin",
    "build",
    "check_structure_defined",
    "with_initial_state",
    "initial_state",
    "initial_states",
    "sound_environment",
    "value",
    "value_vectors",
    "only_these_states",
    "holds",
    "rounding",
    "widened",
    "scheduler",
    "induced",
    "scheduler_choice",
    "scheduler_choices",
    "UserProperty",
    "prepare_property",
    "check_user_property",
    "ModelArrays",
    "export_arrays",
    "check_stochastic",
    "dtmc_from_matrix",
    "restrict_to_reachable",
    "state_values",
    "boolean_variables",
    "ExactValue",
    "build_exact",
    "exact_value",
    "exact_chain",
    "exact_text",
    "fraction_text",
    "same_states",
    "model_of",
    "most_probable_paths",
    "WeightedSum",
    "multi_value",
    "Extremum",
    "region",
    "set_choices",
    "parametric_chain",
    "prove",
    "engine_for",
    "engine_name",
    "extremum",
    "interval_mdp",
    "EXPORT_FORMATS",
    "drn_text",
    "dot_text",
    "explicit_texts",
    "load_drn",
    "robust_check",
    "call",
    "storm_log",
    "run_isolated",
    "run_with_timeout",
    "versions",
    "Program",
    "Model",
    "Property",
    "Formula",
    "Environment",
    "Scheduler",
    "Region",
    "Variable",
    "Hint",
]
