"""Reading results: episodes, crash attribution, behaviour tables, statistics, figures, metric names and videos."""
