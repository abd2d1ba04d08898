"""How FrankenBot is run: supervisord.conf (the processes) and local_llm.py (the optional local model)."""
