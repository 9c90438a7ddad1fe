"""Monte Carlo campaigns over scenarios (issue #10): spec, expansion, batched runs, results
table, figures, report and the threshold designer. Pure core: no ROS import.

``hydro-ftc campaign SPEC.yaml [--workers N | --scheduler ADDRESS] [--out DIR]`` and
``hydro-ftc design-threshold --leak-lpm L``; see docs/campaigns.md.
"""
