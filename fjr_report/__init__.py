"""fjr_report: reports, figures, comparisons and exports of recorded runs."""
