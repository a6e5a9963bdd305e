"""The paper's experiments: Tables 1-4, Figures 1-4 and the fit of its open choices."""
