"""Language-model clients: the OpenAI-compatible chat-completions client the cortex and the anomaly expert use."""

from shared.llm.openai_chat import OpenAIChat, VLMAnswer

__all__ = ["OpenAIChat", "VLMAnswer"]
