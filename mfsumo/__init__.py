"""MetaFollower in SUMO: personalised drivers as SUMO vehicles (TraCI/libsumo bridge, scenarios).

Imports the model core and, for the service-database path, the service; nothing imports this.
Needs the optional extra: `pip install -e ".[sumo]"`.
"""
