"""What people read: the HTML report, figures and plots, RESULTS.md's numbers and tables,
exports of a run's bus, number formatting and output folders."""
