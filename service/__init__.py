"""MetaFollower service: the personalisation REST API over the shared model core."""
