"""The VINN core: numpy and FAISS only (no torch at import), shared by the runtime, the index
builder, the offline protocol (training validation, ablation) and the sim's reference policies.

``vinn``: the action rule (neighbour weights, ``a = sum w s_{t*+k} - s_t``) and the per-frame
tables a VINN policy acts from; ``options``: the rule's settings (``VinnOptions``);
``retrieval``: neighbour search with the state term and the recency buffer; ``faiss_index``: index types, search parameters, reading and writing;
``offline``: the offline evaluation protocol; ``metrics``: z-scored held-out action errors.
"""
