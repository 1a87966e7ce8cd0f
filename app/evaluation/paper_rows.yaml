# The T3 paper's published rows (Li & Zhao 2025, "T3 Planner: A Self-Correcting LLM Framework for
# Robotic Motion Planning with Temporal Logic", arXiv:2510.16767, Table II: task success rate), shown
# beside our rows in every `t3 eval` report for reference. Copied from ../shared/notes/anchors.md
# ("The T3 paper's published results"); nothing here is re-measured.
#
# Table II as we have it gives the overall success rate per method, model and scenario only: the
# by-difficulty split (simple / intermediate / advanced), the average LLM calls and the time per call
# are not in it for these rows and stay null (printed as a dash, never a zero). Table III's trajectory
# planner figures (SR 100 %, AC 2.20, AT 18.49 s over 10 trials) are a different experiment and are not
# copied here. Test sets: household 400, chip 300, navigation 300 rows.
#
# Fields per row: method, model, scenario (household | chip | navigation), success rates (fractions
# 0..1) by difficulty and overall, avg_llm_calls (per instruction), avg_time_per_call_s (seconds).
source: "Li & Zhao 2025, arXiv:2510.16767, Table II (overall success rate)"
filled: true
rows:
  - {method: AutoTAMP, model: gpt-4o, scenario: household, success_rate: {overall: 0.5667}}
  - {method: AutoTAMP, model: gpt-4o, scenario: chip, success_rate: {overall: 0.6129}}
  - {method: AutoTAMP, model: gpt-4o, scenario: navigation, success_rate: {overall: 0.5000}}
  - {method: T3 Planner, model: gpt-4o, scenario: household, success_rate: {overall: 0.9165}}
  - {method: T3 Planner, model: gpt-4o, scenario: chip, success_rate: {overall: 0.9160}}
  - {method: T3 Planner, model: gpt-4o, scenario: navigation, success_rate: {overall: 0.8369}}
  - {method: T3 Planner, model: DeepSeek-reasoner, scenario: household, success_rate: {overall: 0.9512}}
  - {method: T3 Planner, model: DeepSeek-reasoner, scenario: chip, success_rate: {overall: 0.9771}}
  - {method: T3 Planner, model: DeepSeek-reasoner, scenario: navigation, success_rate: {overall: 0.9368}}
  - {method: T3 Planner, model: Gemini-2.5-Pro, scenario: household, success_rate: {overall: 0.9474}}
  - {method: T3 Planner, model: Gemini-2.5-Pro, scenario: chip, success_rate: {overall: 0.9812}}
  - {method: T3 Planner, model: Gemini-2.5-Pro, scenario: navigation, success_rate: {overall: 0.9703}}
  - {method: T3 Planner, model: distilled Qwen3-4B, scenario: household, success_rate: {overall: 0.9252}}
  - {method: T3 Planner, model: distilled Qwen3-4B, scenario: chip, success_rate: {overall: 0.9717}}
  - {method: T3 Planner, model: distilled Qwen3-4B, scenario: navigation, success_rate: {overall: 0.9226}}
