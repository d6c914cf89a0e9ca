"""Generated from Apollo's .proto files."""
