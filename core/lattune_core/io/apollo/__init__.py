"""Apollo's cyber records and protobuf messages: what an Apollo drive is made of."""
