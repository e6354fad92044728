"""Pure evaluation: intervals, paired tests, model metrics, campaign reports, tables,
pictures; runs no simulator."""
