"""Cerebellum: runs the program against the brainstem and routes anomalies."""
