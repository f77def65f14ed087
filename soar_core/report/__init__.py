"""`soar report`: learning curves to tables, figures and report.md. `build` is the entry point;
`load` reads run folders and tables into rows, `data` normalises and prepares them, `tables`
and `markdown` write the aggregates and report.md, `figures` (with `style`) draws, `stats` holds
the statistics (IQM, stratified bootstrap CIs, steps to reach), and `reference`, `vs_reference`
and `paper_curves/` the paper's released curves to compare with. It imports no learner and no
torch (an import-linter contract)."""
