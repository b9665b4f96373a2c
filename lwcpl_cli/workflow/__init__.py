"""Pipeline orchestration: the steps shared by the CLI, the one-shot pipeline and the tests (steps), the one-shot run (one_shot) and its report (report)."""
