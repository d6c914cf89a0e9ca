"""The app's own widgets: plots, forms and tables."""
