"""The paper's benchmark (`lwcpl benchmark`): Table I, Fig. 3, closed form vs non-convex.

- :mod:`trials`    one trial of Table I / Fig. 3 (protocol, split, fields, metrics)
- :mod:`runner`    trials over processes, summaries beside the paper's values
- :mod:`nonconvex` Lin et al.'s hyperspherical row-by-row estimator
- :mod:`compare`   closed form against it, time and Ñ error at several K
- :mod:`report`    markdown, JSON, PNG
"""
