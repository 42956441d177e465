"""The report: the study's pages made from the step outputs (``study``), their provenance (``provenance``), the
README's results block (``readme_results``) and DVC's offline plots page (``plots_html``)."""
