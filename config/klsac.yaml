klsac: {}
