"""`soar report`: learning curves to tables, figures and report.md (`build`), with the data
preparation (`data`), the figures (`figures`), the statistics (`stats`: IQM, bootstrap CIs,
steps-to-reach), and the paper's released curves to compare with (`reference`, `vs_reference`,
`paper_curves/`). It imports no learner and no torch (an import-linter contract)."""
