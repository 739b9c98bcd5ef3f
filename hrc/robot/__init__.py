"""The robot side: receive FRAMEs, infer intent, plan, and drive the arm."""
