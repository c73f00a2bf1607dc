"""The command stage: estimate -> robot offset / velocity commands."""
