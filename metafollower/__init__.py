"""MetaFollower model core: events, IDM, the LSTM-IDM network, the simulator, adaptation, artifacts.

Imported by both the trainer and the service; imports neither.
"""

__version__ = "0.1.0"
