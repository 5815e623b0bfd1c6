"""Tasks: ordered stages of meta-skills, the plan JSON a VLM emits, and concept layouts."""
