"""OpenAI-compatible endpoints (``openai:``, ``openai-audio:``): scorer, generator, HTTP client, audio."""
